"""A Robotiq 2F-85 / 2F-140 on Modbus RTU (slave 9, 115200 8N1), over pyserial's socket://.

Register map of the 2F-85 & 2F-140 instruction manual, section 4 (Control):
robot output (write, FC16) from register 1000 (0x03E8), bytes 0..15 big-endian in
registers: byte 0 ACTION REQUEST (rACT bit 0, rGTO bit 3, rATR bit 4, rARD bit 5),
bytes 1-2 reserved, byte 3 rPR (position request), byte 4 rSP (speed), byte 5 rFR
(force). Robot input (read, FC03 or FC04) from register 2000 (0x07D0): byte 0 GRIPPER
STATUS (gACT bit 0, gGTO bit 3, gSTA bits 4-5, gOBJ bits 6-7), byte 1 reserved, byte 2
FAULT STATUS (gFLT bits 0-3, kFLT bits 4-7), byte 3 gPR (position request echo), byte 4
gPO (position), byte 5 gCU (current, x10 mA).

Activation takes `activation_s`, a motion `motion_s`; the fingers stop on what the
model says they meet. Width in metres maps linearly to positions: `open_position`
(default 0) is `max_width`, `closed_position` (default 255) is 0.

Start: ``RobotiqGripperEmulator(model).start()``; open ``emulator.url`` with pyserial.
"""
from __future__ import annotations

import threading
import time
from typing import Protocol

from sim.devices.modbus_server import RobotiqRegisterSlave, regs_to_bytes


class GripperModel(Protocol):
    """What the fingers meet. Widths in metres."""

    def move(self, target_width: float, force: float) -> tuple[float, bool]:
        """Move towards `target_width` with `force` in [0, 1]; return (width reached, stopped on an object)."""
        ...


class FreeFingers:
    """A gripper model with nothing between the fingers."""

    def __init__(self, object_width: float | None = None, width: float = 1.0) -> None:
        self.width = width  # starts wider than any gripper: fully open
        self.object_width = object_width

    def move(self, target_width: float, force: float) -> tuple[float, bool]:
        start, self.width = self.width, target_width
        if self.object_width is not None and target_width < self.object_width <= start + 1e-9:
            self.width = self.object_width
            return self.width, True
        return self.width, False


class RobotiqGripperEmulator(RobotiqRegisterSlave):
    def __init__(self, model: GripperModel | None = None, *, slave: int = 9, max_width: float = 0.085,
                 open_position: int = 0, closed_position: int = 255, activation_s: float = 0.05,
                 motion_s: float = 0.05, host: str = "127.0.0.1", port: int = 0) -> None:
        super().__init__(slave, host, port)
        self.model: GripperModel = model if model is not None else FreeFingers()
        self.max_width = float(max_width)
        self.open_position = int(open_position)
        self.closed_position = int(closed_position)
        self.activation_s = float(activation_s)
        self.motion_s = float(motion_s)
        self.fault = 0  # gFLT the gripper reports; tests may set device faults here
        self._activation_t: float | None = None
        self._pending_goto = False
        self._position = self.open_position
        self._motion: tuple[float, float, int, int, bool, bool] | None = None  # t0, t1, p0, p1, hit, closing
        self._stroke: tuple[threading.Event, dict, int] | None = None  # the model's stroke while it runs

    # -- geometry ---------------------------------------------------------------------
    def width_of(self, position: int) -> float:
        span = self.closed_position - self.open_position
        frac = (self.closed_position - min(max(position, min(self.open_position, self.closed_position)),
                                           max(self.open_position, self.closed_position))) / span
        return self.max_width * frac

    def position_of(self, width: float) -> int:
        frac = min(max(width / self.max_width, 0.0), 1.0)
        return int(round(self.closed_position - frac * (self.closed_position - self.open_position)))

    # -- state ------------------------------------------------------------------------
    def _activated(self, now: float) -> bool:
        return self._activation_t is not None and now - self._activation_t >= self.activation_s

    def _start_motion(self, now: float) -> None:
        """The model moves the fingers in a thread of its own (a simulated stroke takes
        physics steps): the request is answered at once, and the status says "moving"
        until the stroke is done and `motion_s` has passed, as the device's would."""
        target = self.output[3]
        force = self.output[5] / 255.0
        p0 = self._position_at(now)
        stroke: dict = {}
        done = threading.Event()

        def move() -> None:
            try:
                stroke["result"] = self.model.move(self.width_of(target), force)
            finally:
                done.set()

        threading.Thread(target=move, name="robotiq-stroke", daemon=True).start()
        self._stroke = (done, stroke, target)
        self._motion = (now, now + self.motion_s, p0, target, False, target > p0)
        self._pending_goto = False

    def _settle_stroke(self, now: float) -> bool:
        """Fold a finished stroke into the motion; False while the model still moves."""
        if self._stroke is None:
            return True
        done, stroke, target = self._stroke
        if not done.is_set():
            return False
        self._stroke = None
        width, hit = stroke.get("result", (self.width_of(target), False))
        if self._motion is not None:
            t0, t1, p0, _, _, closing = self._motion
            p1 = self.position_of(width) if hit else target
            self._motion = (t0, max(t1, now), p0, p1, hit, p1 > p0 or closing)
        return True

    def _position_at(self, now: float) -> int:
        if self._motion is None:
            return self._position
        t0, t1, p0, p1, _, _ = self._motion
        if now >= t1 and self._stroke is None:
            self._position = p1
            return p1
        return int(round(p0 + (p1 - p0) * min(1.0, (now - t0) / max(t1 - t0, 1e-9))))

    def _tick(self, now: float) -> None:
        if self._pending_goto and self._activated(now):
            if self.fault == 0x05:
                self.fault = 0
            self._start_motion(now)

    def write_registers(self, address: int, values: list[int]) -> int | None:
        start = self.output_start(address, len(values))
        if start is None:
            return 0x02
        now = time.monotonic()
        was_act, was_gto, was_pr = self.rACT, self.rGTO, self.output[3]
        self.output[2 * start: 2 * (start + len(values))] = regs_to_bytes(values)
        if not self.rACT:  # reset: clears faults, stops
            self._position = self._position_at(now)
            self._activation_t, self._motion, self._pending_goto = None, None, False
            self.fault = 0
            return None
        if not was_act:
            self._activation_t = now
            self.fault = 0
        if self.rGTO and (not was_gto or self.output[3] != was_pr or self._motion is None):
            if self._activated(now):
                self._start_motion(now)
            else:
                self._pending_goto = True
                self.fault = 0x05  # action delayed: activation must complete first
        elif not self.rGTO and self._motion is not None:
            self._position = self._position_at(now)
            self._motion = None
        return None

    def status_bytes(self, now: float | None = None) -> bytes:
        now = time.monotonic() if now is None else now
        self._tick(now)
        settled = self._settle_stroke(now)
        sta = 0 if not self.rACT else (3 if self._activated(now) else 1)
        obj = 0
        moving = False
        if self.rGTO and self._motion is not None:
            t0, t1, p0, p1, hit, closing = self._motion
            moving = now < t1 or not settled
            obj = 0 if moving else ((2 if closing else 1) if hit else 3)
        elif self.rGTO and sta == 3:
            obj = 3
        status = (int(self.rACT) | (int(self.rGTO) << 3) | (sta << 4) | (obj << 6)) & 0xFF
        position = self._position_at(now)
        current = 0x10 if moving or obj in (1, 2) else 0
        out = bytearray(2 * self.N_REGISTERS)
        out[0], out[2], out[3], out[4], out[5] = status, self.fault & 0x0F, self.output[3], position, current
        return bytes(out)
