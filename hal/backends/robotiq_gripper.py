"""Robotiq 2F-85 / 2F-140 adaptive grippers over Modbus RTU (`backend = "robotiq"`).

Protocol (2F-85 & 2F-140 instruction manual, section 4 "Control"; docs/protocols/robotiq-2f.md):
slave 9, 115200 8N1, CRC-16/MODBUS. Commands are FC16 writes of 3 registers from 1000
(0x03E8): ACTION REQUEST (rACT bit 0, rGTO bit 3, rATR bit 4), two reserved bytes,
rPR position request, rSP speed, rFR force. Status is an FC04 (or FC03) read of 3
registers from 2000 (0x07D0): GRIPPER STATUS (gACT, gGTO, gSTA bits 4-5, gOBJ bits 6-7),
a reserved byte, FAULT STATUS (gFLT), gPR echo, gPO position, gCU current.

Activation as the manual's example: clear rACT, set rACT, poll until gSTA = 3. A move
writes rGTO = 0 then rGTO = 1 with the new request (so a repeated request re-triggers),
then polls until the position echo matches and gOBJ leaves 0 ("in motion"); gOBJ 1 or 2
means the fingers stopped on an object. Widths map linearly: `open_position` is
`max_width`, `closed_position` is 0 m.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, ClassVar

from hal.actions import Action, Routine, run_blocking
from hal.backends.modbus_rtu import READ_HOLDING, READ_INPUT, ModbusRtuLink, registers_to_bytes
from hal.errors import DeviceDisconnected, DeviceFault, DeviceTimeout, ProtocolError
from hal.interfaces import ParallelGripper
from hal.registry import BackendContext, Option
from hal.types import GripperReading

OUTPUT_REGISTER = 1000  # 0x03E8
INPUT_REGISTER = 2000  # 0x07D0

MODELS = {  # stroke (m), grip force range (N), from the manual's specifications
    "2f-85": (0.085, 20.0, 235.0),
    "2f-140": (0.140, 10.0, 125.0),
}

GRIPPER_FAULTS = {
    0x05: "action delayed, activation (re-activation) must be completed prior to performing the action",
    0x07: "the activation bit must be set prior to performing the action",
    0x08: "maximum operating temperature exceeded",
    0x09: "no communication during at least 1 second",
    0x0A: "under minimum operating voltage",
    0x0B: "automatic release in progress",
    0x0C: "internal fault",
    0x0D: "activation fault",
    0x0E: "overcurrent triggered",
    0x0F: "automatic release completed",
}
TRANSIENT_FAULTS = {0x05}  # the gripper executes the request once activation completes


class RobotiqStatusBits:
    """The GRIPPER STATUS bits Robotiq's 2F grippers and the EPick read the same way."""

    gSTA: int
    gOBJ: int

    @property
    def activated(self) -> bool:
        return self.gSTA == 3

    @property
    def object_detected(self) -> bool:
        """Stopped on an object (2F: fingers; EPick: vacuum reached): gOBJ 1 or 2."""
        return self.gOBJ in (1, 2)


@dataclass(frozen=True)
class GripperStatus(RobotiqStatusBits):
    """The 6 status bytes of a Robotiq 2F, decoded."""

    gACT: int
    gGTO: int
    gSTA: int
    gOBJ: int
    gFLT: int
    kFLT: int
    gPR: int
    gPO: int
    gCU: int

    @property
    def moving(self) -> bool:
        return self.gGTO == 1 and self.gOBJ == 0


def decode_status(data: bytes, device: str = "gripper", operation: str = "decode") -> GripperStatus:
    """Bytes 0..5 of the robot input registers (a register read's payload)."""
    if len(data) < 6:
        raise ProtocolError(device, operation, f"status needs 6 bytes, got {len(data)}")
    b0 = data[0]
    return GripperStatus(gACT=b0 & 1, gGTO=(b0 >> 3) & 1, gSTA=(b0 >> 4) & 3, gOBJ=(b0 >> 6) & 3,
                         gFLT=data[2] & 0x0F, kFLT=(data[2] >> 4) & 0x0F, gPR=data[3], gPO=data[4], gCU=data[5])


def action_registers(act: bool, goto: bool, position: int, speed: int, force: int, atr: bool = False) -> list[int]:
    """The 3 output registers: ACTION REQUEST | reserved, reserved | rPR, rSP | rFR."""
    action = int(act) | (int(goto) << 3) | (int(atr) << 4)
    for name, v in (("position", position), ("speed", speed), ("force", force)):
        if not 0 <= v <= 255:
            raise ValueError(f"{name} byte {v} outside 0..255")
    return [action << 8, position, (speed << 8) | force]


def fault_error(device: str, operation: str, code: int, table: dict[int, str]) -> DeviceFault:
    return DeviceFault(device, operation, f"gFLT {code:#04x}: {table.get(code, 'unknown fault')}")


class RobotiqModbusDevice:
    """Mixin: the Modbus link, the register I/O and the reconnect-on-read policy."""

    OUTPUT_REGISTER: ClassVar[int] = OUTPUT_REGISTER
    INPUT_REGISTER: ClassVar[int] = INPUT_REGISTER
    name: str
    link: ModbusRtuLink
    status_function: int
    poll_interval: float

    def _status_bytes(self, operation: str) -> bytes:
        """Read the 3 status registers; a read has no side effect, so a dropped link is
        reopened and the read tried once more before giving up."""
        try:
            regs = self.link.read_registers(operation, self.INPUT_REGISTER, 3, self.status_function)
        except DeviceDisconnected:
            regs = self.link.read_registers(operation, self.INPUT_REGISTER, 3, self.status_function)
        return registers_to_bytes(regs)

    def _write(self, operation: str, registers: list[int]) -> None:
        self.link.write_registers(operation, self.OUTPUT_REGISTER, registers)

    def _poll(self, operation: str, done, timeout: float, what: str):
        """Read status until `done(status)` or `timeout` seconds pass (blocking)."""
        return run_blocking(self._polling(operation, done, timeout, what))

    def _polling(self, operation: str, done, timeout: float, what: str) -> Routine:
        """`_poll` as a routine: one status read per slice, `poll_interval` between them."""
        deadline = time.monotonic() + timeout
        while True:
            status = self._decode(self._status_bytes(operation), operation)
            self._check_fault(status, operation)
            if done(status):
                return status
            if time.monotonic() >= deadline:
                raise DeviceTimeout(self.name, operation, f"{what} not done within {timeout:.2f} s (status {status})")
            yield self.poll_interval

    def _decode(self, data: bytes, operation: str):
        raise NotImplementedError

    def _check_fault(self, status, operation: str) -> None:
        raise NotImplementedError


def modbus_options(slave: int = 9) -> dict[str, Option]:
    return {
        "port": Option(str, doc="pyserial URL: /dev/ttyUSB0, socket://HOST:PORT, loop://"),
        "slave": Option(int, slave, "Modbus slave id"),
        "baudrate": Option(int, 115200, "baud rate (8N1)"),
        "timeout": Option((int, float), 0.5, "seconds to wait for each Modbus answer"),
        "status_function": Option(int, READ_INPUT, "3 (read holding) or 4 (read input registers) for status"),
        "activation_timeout": Option((int, float), 5.0, "seconds for activation to complete"),
        "poll_interval": Option((int, float), 0.01, "seconds between status polls"),
    }


class RobotiqGripper(RobotiqModbusDevice, ParallelGripper):
    OPTIONS = {
        **modbus_options(),
        "model": Option(str, "2f-85", "2f-85 or 2f-140: stroke and force range"),
        "max_width": Option((int, float), None, "opening at `open_position`, metres (default: the model's stroke)"),
        "open_position": Option(int, 0, "position byte of the full opening"),
        "closed_position": Option(int, 255, "position byte of zero width"),
        "speed": Option((int, float), 1.0, "finger speed, fraction of the maximum"),
        "force": Option((int, float), None, "default grip force, N (default: the maximum)"),
        "motion_timeout": Option((int, float), 5.0, "seconds for a motion to end"),
    }

    def __init__(self, name: str, port: str, *, slave: int = 9, baudrate: int = 115200, timeout: float = 0.5,
                 status_function: int = READ_INPUT, model: str = "2f-85", max_width: float | None = None,
                 open_position: int = 0, closed_position: int = 255, speed: float = 1.0,
                 force: float | None = None, activation_timeout: float = 5.0, motion_timeout: float = 5.0,
                 poll_interval: float = 0.01) -> None:
        super().__init__(name)
        if model not in MODELS:
            raise ValueError(f"model {model!r} is not one of {sorted(MODELS)}")
        if status_function not in (READ_HOLDING, READ_INPUT):
            raise ValueError(f"status_function must be 3 or 4, got {status_function}")
        if open_position == closed_position:
            raise ValueError("open_position and closed_position must differ")
        stroke, self.force_min, self.force_max = MODELS[model]
        self.max_width = float(stroke if max_width is None else max_width)
        self.open_position, self.closed_position = int(open_position), int(closed_position)
        self.speed = float(speed)
        self.default_force = float(self.force_max if force is None else force)
        self.status_function = int(status_function)
        self.activation_timeout = float(activation_timeout)
        self.motion_timeout = float(motion_timeout)
        self.poll_interval = float(poll_interval)
        self.link = ModbusRtuLink(name, port, slave, baudrate, timeout)

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> "RobotiqGripper":
        kw = {k: options[k] for k in cls.OPTIONS if k in options and options[k] is not None and k != "port"}
        return cls(name, options["port"], **kw)

    # -- mapping --------------------------------------------------------------------
    def position_for(self, width: float) -> int:
        frac = min(max(float(width) / self.max_width, 0.0), 1.0)
        return int(round(self.closed_position - frac * (self.closed_position - self.open_position)))

    def width_for(self, position: int) -> float:
        lo, hi = sorted((self.open_position, self.closed_position))
        p = min(max(position, lo), hi)
        return self.max_width * (self.closed_position - p) / (self.closed_position - self.open_position)

    def force_byte(self, force: float | None) -> int:
        f = self.default_force if force is None else float(force)
        frac = (f - self.force_min) / (self.force_max - self.force_min)
        return int(round(min(max(frac, 0.0), 1.0) * 255))

    def _speed_byte(self) -> int:
        return int(round(min(max(self.speed, 0.0), 1.0) * 255))

    # -- protocol -------------------------------------------------------------------
    def _decode(self, data: bytes, operation: str) -> GripperStatus:
        return decode_status(data, self.name, operation)

    def _check_fault(self, status: GripperStatus, operation: str) -> None:
        if status.gFLT and status.gFLT not in TRANSIENT_FAULTS:
            raise fault_error(self.name, operation, status.gFLT, GRIPPER_FAULTS)

    def status(self) -> GripperStatus:
        return self._call("status", lambda: self._decode(self._status_bytes("status"), "status"))

    # -- lifecycle hooks ------------------------------------------------------------
    def _on_configure(self) -> None:
        self.link.open("configure")
        self._decode(self._status_bytes("configure"), "configure")  # the gripper answers

    def _on_activate(self) -> None:
        self._write("activate", action_registers(False, False, 0, 0, 0))
        self._write("activate", action_registers(True, False, 0, 0, 0))
        self._poll("activate", lambda s: s.activated, self.activation_timeout, "activation")

    def _on_deactivate(self) -> None:
        self._write("deactivate", action_registers(True, False, 0, 0, 0))

    def _on_close(self) -> None:
        self.link.close()

    # -- role hooks -----------------------------------------------------------------
    def _going(self, operation: str, position: int, force: int) -> Routine:
        """A stroke to `position`: rGTO cleared then set with the request, then the status
        polled until the fingers stop there or on something. Stopped mid-stroke, rGTO is
        cleared: the fingers stop where they are and keep their force on what they hold."""
        speed = self._speed_byte()
        self._write(operation, action_registers(True, False, position, speed, force))
        self._write(operation, action_registers(True, True, position, speed, force))
        try:
            status = yield from self._polling(operation, lambda s: s.gGTO == 1 and s.gPR == position and s.gOBJ != 0,
                                              self.motion_timeout, f"move to position {position}")
        except GeneratorExit:
            self._write(operation, action_registers(True, False, position, speed, force))
            raise
        return GripperReading(self.width_for(status.gPO), status.object_detected, time.monotonic())

    def _start_open(self, width: float | None) -> Action[GripperReading]:
        position = self.open_position if width is None else self.position_for(width)
        return self._action("open", self._going("open", position, self.force_byte(None)))

    def _start_close_jaws(self, force: float | None) -> Action[GripperReading]:
        return self._action("close_jaws", self._going("close_jaws", self.closed_position, self.force_byte(force)))

    def _full_opening(self) -> float:
        return self.max_width  # the model's stroke, or the declared `max_width`

    def _open(self, width: float | None) -> GripperReading:
        return self._start_open(width).wait()

    def _close_jaws(self, force: float | None) -> GripperReading:
        return self._start_close_jaws(force).wait()

    def _reading(self) -> GripperReading:
        status = self._decode(self._status_bytes("reading"), "reading")
        self._check_fault(status, "reading")
        return GripperReading(self.width_for(status.gPO), status.object_detected, time.monotonic())
