"""A Robotiq EPick vacuum gripper on Modbus RTU (slave 9, 115200 8N1), over socket://.

Register layout of the EPick instruction manual, section 4 (Control), the same frame
as the 2F grippers: robot output from register 1000 (FC16), robot input from register
2000 (FC03/FC04), big-endian bytes in registers.

output byte 0 ACTION REQUEST: rACT bit 0, rMOD bits 1-2 (0 automatic, 1 advanced),
       rGTO bit 3, rATR bit 4; byte 3 rPR: pressure request (kPa, 100 = atmosphere:
       < 100 grip with that absolute pressure as the vacuum target, 100 passive
       release, > 100 active release / blow-off); byte 4 rSP: grip timeout (x 0.1 s,
       advanced mode); byte 5 rFR: minimum pressure for "object detected" (advanced).
input  byte 0 GRIPPER STATUS: gACT bit 0, gMOD bits 1-2, gGTO bit 3, gSTA bits 4-5
       (0 not activated, 3 operational), gOBJ bits 6-7 (0 regulating / unknown,
       1 object detected at minimum vacuum, 2 object detected at maximum vacuum,
       3 no object: lost, dropped or grip timeout); byte 1 gVAS bits 0-1 (0 standby,
       1 gripping, 2 passive releasing, 3 active releasing); byte 2 gFLT bits 0-3
       (0 none, 3 porous material detected, 5 action delayed: activation first,
       6 grip timeout, 8+ device faults); byte 3 gPR echo; byte 4 gPO actual pressure
       (kPa, 100 = atmosphere, vacuum = 100 - gPO); byte 5 reserved.

Start: ``EPickEmulator(model).start()``; the model decides whether the cup seals
(`sim.devices.sim_models.SimSuctionModel` asks the pybullet seal model).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

from sim.devices.modbus_server import RobotiqRegisterSlave, regs_to_bytes

ATMOSPHERE = 100  # pressure byte of ambient air

FAULT_POROUS = 0x03
FAULT_ACTION_DELAYED = 0x05
FAULT_GRIP_TIMEOUT = 0x06


@dataclass(frozen=True)
class SuctionState:
    """What the controller's pump and sensor see: on or off, and the vacuum under the cup
    (kPa below ambient). Object detection and the porous fault follow from the vacuum
    alone, as the device decides them; the model says nothing of why."""

    on: bool
    vacuum_kpa: float


class SuctionModel(Protocol):
    def grip(self) -> SuctionState:
        """Vacuum on: seal on whatever is under the cup, if it can."""
        ...

    def release(self) -> SuctionState:
        """Vacuum off; the object (if any) leaves the cup."""
        ...

    def state(self) -> SuctionState: ...


class FixedSurface:
    """A suction model without a world: seals at `vacuum_kpa`, or leaks down to `leak_kpa`
    (0: nothing under the cup; a few kPa: air flowing through a porous surface)."""

    def __init__(self, seals: bool = True, vacuum_kpa: float = 60.0, leak_kpa: float = 0.0) -> None:
        self.seals, self.vacuum_kpa, self.leak_kpa = seals, vacuum_kpa, leak_kpa
        self._state = SuctionState(False, 0.0)

    def grip(self) -> SuctionState:
        self._state = SuctionState(True, self.vacuum_kpa if self.seals else self.leak_kpa)
        return self._state

    def release(self) -> SuctionState:
        self._state = SuctionState(False, 0.0)
        return self._state

    def state(self) -> SuctionState:
        return self._state


class EPickEmulator(RobotiqRegisterSlave):
    def __init__(self, model: SuctionModel | None = None, *, slave: int = 9, activation_s: float = 0.02,
                 porous_vacuum_kpa: float = 4.0, default_min_vacuum_kpa: float = 15.0,
                 host: str = "127.0.0.1", port: int = 0) -> None:
        super().__init__(slave, host, port)
        self.model: SuctionModel = model if model is not None else FixedSurface()
        self.activation_s = float(activation_s)
        self.porous_vacuum_kpa = float(porous_vacuum_kpa)
        self.default_min_vacuum_kpa = float(default_min_vacuum_kpa)
        self.fault = 0  # a device fault to report (tests); object-level faults are computed
        self._activation_t: float | None = None
        self._vas = 0
        self._gripping = False
        self._pending = False

    @property
    def rMOD(self) -> int:
        return (self.output[0] >> 1) & 0x03

    def _activated(self, now: float) -> bool:
        return self._activation_t is not None and now - self._activation_t >= self.activation_s

    def _apply(self, now: float) -> None:
        """Act on the output registers: grip, or release."""
        pr = self.output[3]
        if self.rGTO and pr < ATMOSPHERE:
            if not self._activated(now):
                self._pending = True
                return
            self._pending = False
            if not self._gripping:
                self.model.grip()
                self._gripping = True
            self._vas = 1
        else:
            self._pending = False
            if self._gripping or self.model.state().on:
                self.model.release()
            self._gripping = False
            self._vas = 3 if (self.rGTO and pr > ATMOSPHERE) else (2 if self.rACT else 0)

    def write_registers(self, address: int, values: list[int]) -> int | None:
        start = self.output_start(address, len(values))
        if start is None:
            return 0x02
        now = time.monotonic()
        was_act = self.rACT
        self.output[2 * start: 2 * (start + len(values))] = regs_to_bytes(values)
        if not self.rACT:
            if self._gripping:
                self.model.release()
            self._activation_t, self._gripping, self._pending, self._vas, self.fault = None, False, False, 0, 0
            return None
        if not was_act:
            self._activation_t = now
        self._apply(now)
        return None

    def status_bytes(self, now: float | None = None) -> bytes:
        now = time.monotonic() if now is None else now
        if self._pending and self._activated(now):
            self._apply(now)
        sta = 0 if not self.rACT else (3 if self._activated(now) else 1)
        fault = self.fault
        obj = 0
        vacuum = 0.0
        if self._gripping:
            s = self.model.state()
            max_vac = ATMOSPHERE - self.output[3]
            min_vac = (ATMOSPHERE - self.output[5]) if self.rMOD == 1 else self.default_min_vacuum_kpa
            vacuum = min(s.vacuum_kpa, max_vac) if s.on else 0.0
            if vacuum >= min_vac:
                obj = 2 if vacuum >= max_vac - 1.0 else 1
            else:  # the pump runs and air keeps flowing in: no object
                obj = 3
                if fault == 0 and vacuum >= self.porous_vacuum_kpa:  # a partial vacuum: air through the part
                    fault = FAULT_POROUS
        elif self._pending:
            fault = fault or FAULT_ACTION_DELAYED
        status = int(self.rACT) | (self.rMOD << 1) | (int(self.rGTO) << 3) | (sta << 4) | (obj << 6)
        out = bytearray(2 * self.N_REGISTERS)
        out[0], out[1], out[2], out[3] = status & 0xFF, self._vas, fault & 0x0F, self.output[3]
        out[4] = max(0, min(255, int(round(ATMOSPHERE - vacuum))))
        return bytes(out)
