"""A CANopen load cell on python-can (the `virtual` interface in tests), 11-bit ids.

The layout of docs/protocols/canopen-scale.md (CiA 301 predefined connection set):

    NMT       0x000          [cs, node]   0x01 start, 0x02 stop, 0x80 pre-operational, 0x81 reset
    heartbeat 0x700 + node   [state]      0x00 boot-up, 0x7F pre-operational, 0x05 operational, 0x04 stopped
    TPDO1     0x180 + node   float32 LE net weight (g) | status | ack   every `period` s when operational
    RPDO1     0x200 + node   command | sequence                          0x01 tare, 0x02 zero, 0x03 clear tare

Status bits: 0 stable, 1 over range, 2 under range, 3 net (a tare is set), 7 sensor error.
`ack` echoes the sequence byte of the last RPDO1 executed.

Faults (`faults.inject(kind, times)`): "stale" / "silence" (the next `times` TPDOs are not
sent), "garbage" (the next TPDO is 3 bytes of junk), "error" (sensor-error bit set);
`faults.delay_s` is added to the period.

Start: ``CANopenScaleEmulator(model, channel="cell").start()``; a driver on the same
channel (``can.Bus(interface="virtual", channel="cell")``) talks to it.
"""
from __future__ import annotations

import struct
import threading
import time
from typing import Protocol

import can

from sim.devices.modbus_server import Faults

NMT = 0x000
TPDO1 = 0x180
RPDO1 = 0x200
HEARTBEAT = 0x700

STABLE, OVER_RANGE, UNDER_RANGE, NET, SENSOR_ERROR = 0x01, 0x02, 0x04, 0x08, 0x80
TARE, ZERO, CLEAR_TARE = 0x01, 0x02, 0x03

PRE_OPERATIONAL, OPERATIONAL, STOPPED, BOOT_UP = 0x7F, 0x05, 0x04, 0x00


class ScaleModel(Protocol):
    def gross_grams(self) -> tuple[float, bool]: ...


class CANopenScaleEmulator:
    def __init__(self, model: ScaleModel | None = None, *, channel: str = "pickfirst-can", interface: str = "virtual",
                 node_id: int = 5, period: float = 0.02, heartbeat: float = 0.5, capacity_g: float = 30000.0,
                 underload_g: float = 100.0, autostart: bool = False) -> None:
        if not 1 <= node_id <= 127:
            raise ValueError(f"node id {node_id} outside 1..127")
        from sim.devices.mtsics_emulator import FixedLoad

        self.model: ScaleModel = model if model is not None else FixedLoad()
        self.channel, self.interface = channel, interface
        self.node_id = node_id
        self.period, self.heartbeat = float(period), float(heartbeat)
        self.capacity_g, self.underload_g = float(capacity_g), float(underload_g)
        self.autostart = autostart
        self.faults = Faults()
        self.state = PRE_OPERATIONAL
        self.zero_g = 0.0
        self.tare_g: float | None = None
        self.ack = 0
        self.sent = 0
        self._bus: can.BusABC | None = None
        self._thread: threading.Thread | None = None
        self._running = threading.Event()

    # -- lifecycle --------------------------------------------------------------------
    def start(self) -> "CANopenScaleEmulator":
        if self._running.is_set():
            return self
        self._bus = can.Bus(interface=self.interface, channel=self.channel, ignore_config=True)
        self._running.set()
        self.state = OPERATIONAL if self.autostart else PRE_OPERATIONAL
        self._send(HEARTBEAT + self.node_id, bytes([BOOT_UP]))
        self._thread = threading.Thread(target=self._loop, name=f"canopen-scale-{self.node_id}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def __enter__(self) -> "CANopenScaleEmulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- the node ---------------------------------------------------------------------
    def _send(self, arbitration_id: int, data: bytes) -> None:
        assert self._bus is not None
        self._bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))

    def _loop(self) -> None:
        next_pdo = time.monotonic()
        next_hb = time.monotonic() + self.heartbeat
        while self._running.is_set():
            now = time.monotonic()
            timeout = max(0.0, min(next_pdo, next_hb) - now)
            msg = self._bus.recv(timeout=min(timeout, 0.05)) if self._bus is not None else None
            if msg is not None and not msg.is_extended_id:
                self._handle(msg)
            now = time.monotonic()
            if now >= next_hb:
                self._send(HEARTBEAT + self.node_id, bytes([self.state]))
                next_hb = now + self.heartbeat
            if now >= next_pdo:
                next_pdo = now + self.period + self.faults.delay_s
                if self.state == OPERATIONAL:
                    self._publish()

    def _handle(self, msg: can.Message) -> None:
        data = bytes(msg.data)
        if msg.arbitration_id == NMT and len(data) == 2 and data[1] in (0, self.node_id):
            cs = data[0]
            if cs == 0x01:
                self.state = OPERATIONAL
            elif cs == 0x02:
                self.state = STOPPED
            elif cs == 0x80:
                self.state = PRE_OPERATIONAL
            elif cs in (0x81, 0x82):
                self.state = PRE_OPERATIONAL
                self.tare_g = None
                self._send(HEARTBEAT + self.node_id, bytes([BOOT_UP]))
        elif msg.arbitration_id == RPDO1 + self.node_id and len(data) >= 2 and self.state == OPERATIONAL:
            command, seq = data[0], data[1]
            gross, _ = self.model.gross_grams()
            if command == TARE:
                self.tare_g = gross - self.zero_g
            elif command == ZERO:
                self.zero_g, self.tare_g = gross, None
            elif command == CLEAR_TARE:
                self.tare_g = None
            else:
                return  # unknown command: not acknowledged
            self.ack = seq

    def frame(self) -> bytes:
        """The TPDO1 payload now."""
        gross, stable = self.model.gross_grams()
        above_zero = gross - self.zero_g
        net = above_zero - (self.tare_g or 0.0)
        status = STABLE if stable else 0
        if above_zero > self.capacity_g:
            status |= OVER_RANGE
        if above_zero < -self.underload_g:
            status |= UNDER_RANGE
        if self.tare_g is not None:
            status |= NET
        if self.faults.take("error"):
            status |= SENSOR_ERROR
        return struct.pack("<fBB", net, status, self.ack)

    def _publish(self) -> None:
        if self.faults.take("stale") or self.faults.take("silence"):
            return
        data = b"\xde\xad\x00" if self.faults.take("garbage") else self.frame()
        self._send(TPDO1 + self.node_id, data)
        self.sent += 1
