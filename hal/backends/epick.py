"""A vacuum controller with the Robotiq EPick register layout, over Modbus RTU (`backend = "epick"`).

Protocol (EPick instruction manual, section 4 "Control"; docs/protocols/epick.md): the
Robotiq Modbus RTU frame of the 2F grippers (slave 9, 115200 8N1, FC16 to 1000, FC04 /
FC03 from 2000). Output: ACTION REQUEST (rACT bit 0, rMOD bits 1-2, rGTO bit 3, rATR
bit 4), rPR pressure request (kPa absolute-style byte, 100 = atmosphere: < 100 grip,
100 passive release, > 100 active release), rSP grip timeout (x 0.1 s), rFR minimum
pressure for object detection. Input: GRIPPER STATUS (gACT, gMOD, gGTO, gSTA, gOBJ),
gVAS vacuum actuator status, gFLT, gPR echo, gPO actual pressure (vacuum = 100 - gPO kPa).

`SuctionReading.sealed` is gOBJ 1 or 2 (object detected at minimum / maximum vacuum).
Porous material (gFLT 3) and a grip timeout (gFLT 6) are what the object did, not a
device fault: the reading says "no seal" and `last_fault` names why. Faults 8 and above
are the controller's own and raise DeviceFault.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

from hal.actions import Action, Routine
from hal.backends.modbus_rtu import READ_HOLDING, READ_INPUT, ModbusRtuLink
from hal.backends.robotiq_gripper import (
    GRIPPER_FAULTS,
    RobotiqModbusDevice,
    RobotiqStatusBits,
    fault_error,
    modbus_options,
)
from hal.errors import ProtocolError
from hal.interfaces import SuctionCup
from hal.registry import BackendContext, Option
from hal.types import SuctionReading

log = logging.getLogger(__name__)

ATMOSPHERE = 100
ACTIVE_RELEASE = 0xFF

# The EPick's own codes; from 0x08 on, the controller faults of the Robotiq 2F table
# (not confirmed against the EPick manual: docs/protocols/epick.md).
EPICK_FAULTS = {
    0x03: "porous material detected",
    0x05: "action delayed, activation (re-activation) must be completed prior to action",
    0x06: "grip timeout",
    **{code: text for code, text in GRIPPER_FAULTS.items() if code >= 0x08},
}
OBJECT_FAULTS = {0x03, 0x06}  # outcomes of a grip, not of the controller
TRANSIENT_FAULTS = {0x05}


@dataclass(frozen=True)
class EPickStatus(RobotiqStatusBits):
    gACT: int
    gMOD: int
    gGTO: int
    gSTA: int
    gOBJ: int
    gVAS: int
    gFLT: int
    kFLT: int
    gPR: int
    gPO: int

    @property
    def vacuum_kpa(self) -> float:
        return float(max(0, ATMOSPHERE - self.gPO))

    @property
    def gripping(self) -> bool:
        return self.gGTO == 1 and self.gPR < ATMOSPHERE


def decode_status(data: bytes, device: str = "suction", operation: str = "decode") -> EPickStatus:
    if len(data) < 6:
        raise ProtocolError(device, operation, f"status needs 6 bytes, got {len(data)}")
    b0 = data[0]
    return EPickStatus(gACT=b0 & 1, gMOD=(b0 >> 1) & 3, gGTO=(b0 >> 3) & 1, gSTA=(b0 >> 4) & 3,
                       gOBJ=(b0 >> 6) & 3, gVAS=data[1] & 3, gFLT=data[2] & 0x0F, kFLT=(data[2] >> 4) & 0x0F,
                       gPR=data[3], gPO=data[4])


def action_registers(act: bool, goto: bool, mode: int, pressure: int, timeout: int, minimum: int,
                     atr: bool = False) -> list[int]:
    action = int(act) | ((mode & 3) << 1) | (int(goto) << 3) | (int(atr) << 4)
    for name, v in (("pressure", pressure), ("timeout", timeout), ("minimum", minimum)):
        if not 0 <= v <= 255:
            raise ValueError(f"{name} byte {v} outside 0..255")
    return [action << 8, pressure, (timeout << 8) | minimum]


class EPickSuctionCup(RobotiqModbusDevice, SuctionCup):
    OPTIONS = {
        **modbus_options(),
        "mode": Option(str, "automatic", "automatic or advanced (advanced uses min_vacuum_kpa and grip_timeout)"),
        "max_vacuum_kpa": Option((int, float), 60.0, "vacuum to regulate to, kPa below ambient (0..100)"),
        "min_vacuum_kpa": Option((int, float), 10.0, "vacuum for 'object detected' (advanced mode), kPa"),
        "grip_timeout": Option((int, float), 1.0, "seconds the controller tries to grip (advanced mode)"),
        "seal_timeout": Option((int, float), 1.0, "seconds to wait for the controller's grip verdict"),
    }

    def __init__(self, name: str, port: str, *, slave: int = 9, baudrate: int = 115200, timeout: float = 0.5,
                 status_function: int = READ_INPUT, mode: str = "automatic", max_vacuum_kpa: float = 60.0,
                 min_vacuum_kpa: float = 10.0, grip_timeout: float = 1.0, seal_timeout: float = 1.0,
                 activation_timeout: float = 5.0, poll_interval: float = 0.01) -> None:
        super().__init__(name)
        if mode not in ("automatic", "advanced"):
            raise ValueError(f"mode must be 'automatic' or 'advanced', got {mode!r}")
        if status_function not in (READ_HOLDING, READ_INPUT):
            raise ValueError(f"status_function must be 3 or 4, got {status_function}")
        if not 0 < max_vacuum_kpa <= 100 or not 0 <= min_vacuum_kpa <= max_vacuum_kpa:
            raise ValueError("need 0 <= min_vacuum_kpa <= max_vacuum_kpa <= 100")
        self.mode = 0 if mode == "automatic" else 1
        self.pressure_request = int(round(ATMOSPHERE - max_vacuum_kpa))
        self.minimum_request = int(round(ATMOSPHERE - min_vacuum_kpa))
        self.timeout_request = int(round(min(max(grip_timeout / 0.1, 0), 255)))
        self.seal_timeout = float(seal_timeout)
        self.status_function = int(status_function)
        self.activation_timeout = float(activation_timeout)
        self.poll_interval = float(poll_interval)
        self.link = ModbusRtuLink(name, port, slave, baudrate, timeout)
        self.last_fault: str = ""

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> "EPickSuctionCup":
        kw = {k: options[k] for k in cls.OPTIONS if k in options and options[k] is not None and k != "port"}
        return cls(name, options["port"], **kw)

    # -- protocol -------------------------------------------------------------------
    def _decode(self, data: bytes, operation: str) -> EPickStatus:
        return decode_status(data, self.name, operation)

    def _check_fault(self, status: EPickStatus, operation: str) -> None:
        code = status.gFLT
        if code in OBJECT_FAULTS:
            if self.last_fault != EPICK_FAULTS[code]:
                log.info("%s: %s: %s", self.name, operation, EPICK_FAULTS[code])
            self.last_fault = EPICK_FAULTS[code]
        elif code and code not in TRANSIENT_FAULTS:
            raise fault_error(self.name, operation, code, EPICK_FAULTS)

    def status(self) -> EPickStatus:
        return self._call("status", lambda: self._decode(self._status_bytes("status"), "status"))

    def _regs(self, goto: bool, pressure: int) -> list[int]:
        return action_registers(True, goto, self.mode, pressure, self.timeout_request, self.minimum_request)

    def _as_reading(self, status: EPickStatus) -> SuctionReading:
        return SuctionReading(status.vacuum_kpa if status.gripping else 0.0,
                              status.gripping and status.object_detected, status.gripping, time.monotonic())

    # -- lifecycle hooks ------------------------------------------------------------
    def _on_configure(self) -> None:
        self.link.open("configure")
        self._decode(self._status_bytes("configure"), "configure")

    def _on_activate(self) -> None:
        self._write("activate", action_registers(False, False, 0, 0, 0, 0))
        self._write("activate", self._regs(False, ATMOSPHERE))
        self._poll("activate", lambda s: s.activated, self.activation_timeout, "activation")

    def _on_deactivate(self) -> None:
        self._write("deactivate", self._regs(False, ATMOSPHERE))

    def _on_close(self) -> None:
        self.link.close()

    # -- role hooks -----------------------------------------------------------------
    def _set(self, on: bool) -> SuctionReading:
        return self._start_set(on).wait()

    def _release(self) -> SuctionReading:
        return self._start_release().wait()

    def _start_set(self, on: bool) -> Action[SuctionReading]:
        return self._action("on" if on else "off", self._switching(on))

    def _start_release(self) -> Action[SuctionReading]:
        return self._action("release", self._releasing())

    def _switching(self, on: bool) -> Routine:
        """Vacuum on: the request, then the vacuum building up until the gripper's verdict
        (gOBJ leaves 0) or `seal_timeout`; off: the passive release."""
        operation = "on" if on else "off"
        self.last_fault = ""
        if on:
            pr = self.pressure_request
            self._write(operation, self._regs(True, pr))
            # the request is taken once echoed; then wait for the verdict (gOBJ leaves 0)
            yield from self._polling(operation, lambda s: s.gGTO == 1 and s.gPR == pr, self.seal_timeout,
                                     "grip request")
            deadline = time.monotonic() + self.seal_timeout
            while True:
                status = self._decode(self._status_bytes(operation), operation)
                self._check_fault(status, operation)
                if status.gOBJ != 0 or time.monotonic() >= deadline:
                    return self._as_reading(status)
                yield self.poll_interval
        self._write(operation, self._regs(False, ATMOSPHERE))
        status = yield from self._polling(operation, lambda s: s.gGTO == 0, self.seal_timeout, "passive release")
        return self._as_reading(status)

    def _releasing(self) -> Routine:
        self._write("release", self._regs(True, ACTIVE_RELEASE))
        yield from self._polling("release", lambda s: s.gGTO == 1 and s.gPR == ACTIVE_RELEASE, self.seal_timeout,
                                 "active release")
        self._write("release", self._regs(False, ATMOSPHERE))
        status = yield from self._polling("release", lambda s: s.gGTO == 0, self.seal_timeout, "release")
        return self._as_reading(status)

    def _reading(self) -> SuctionReading:
        status = self._decode(self._status_bytes("reading"), "reading")
        self._check_fault(status, "reading")
        return self._as_reading(status)
