"""A CANopen load cell on python-can (`backend = "canopen"`), 11-bit identifiers.

Layout (docs/protocols/canopen-scale.md; CiA 301 predefined connection set):
TPDO1 0x180+node, 6 bytes: float32 little-endian net weight in grams, a status byte
(bit 0 stable, bit 1 over range, bit 2 under range, bit 3 net, bit 7 sensor error), the
sequence number of the last command executed. RPDO1 0x200+node, 2 bytes: command (0x01
tare, 0x02 zero, 0x03 clear tare) and a sequence number, acknowledged in the TPDO.
NMT start (0x000 [0x01, node]) on configure, and again whenever the node's boot-up
message (0x700+node, [0x00]) shows it rebooted: as an NMT master does (CiA 302), so that a
load cell that lost power for a moment comes back to operational and its readings resume
without `recover()`.

A receiver thread keeps the newest TPDO with its (monotonic) arrival time; `reading()`
returns it only if it is younger than `stale_periods` PDO periods (else DeviceFault:
a stale reading is a fault), raises ProtocolError if the newest frame did not parse,
DeviceFault for over / under range or a sensor error.
"""
from __future__ import annotations

import math
import struct
import threading
import time
from dataclasses import dataclass
from typing import Any

from hal.errors import DeviceDisconnected, DeviceFault, DeviceTimeout, HalError, ProtocolError
from hal.interfaces import Scale, check_fresh
from hal.registry import BackendContext, Option
from hal.types import ScaleReading

NMT = 0x000
TPDO1 = 0x180
RPDO1 = 0x200
HEARTBEAT = 0x700
NMT_START = 0x01
BOOT_UP = 0x00

STABLE, OVER_RANGE, UNDER_RANGE, NET, SENSOR_ERROR = 0x01, 0x02, 0x04, 0x08, 0x80
TARE, ZERO, CLEAR_TARE = 0x01, 0x02, 0x03


@dataclass(frozen=True)
class WeightPdo:
    grams: float
    status: int
    ack: int

    @property
    def stable(self) -> bool:
        return bool(self.status & STABLE)


def parse_tpdo(data: bytes, device: str = "scale", operation: str = "parse") -> WeightPdo:
    """Decode a TPDO1 payload. ProtocolError for anything but 6 bytes with a finite weight."""
    data = bytes(data)
    if len(data) != 6:
        raise ProtocolError(device, operation, f"TPDO1 has {len(data)} bytes, expected 6 ({data.hex(' ')})")
    grams, status, ack = struct.unpack("<fBB", data)
    if not math.isfinite(grams):
        raise ProtocolError(device, operation, f"weight is not a finite number ({data.hex(' ')})")
    return WeightPdo(float(grams), status, ack)


def command_pdo(command: int, sequence: int) -> bytes:
    return bytes([command & 0xFF, sequence & 0xFF])


class CANopenScale(Scale):
    OPTIONS = {
        "interface": Option(str, "socketcan", "python-can interface: socketcan, pcan, virtual, ..."),
        "channel": Option(str, doc="python-can channel: can0, PCAN_USBBUS1, a virtual channel name"),
        "node_id": Option(int, 5, "CANopen node id (1..127)"),
        "bitrate": Option(int, None, "bus bit rate, where the interface sets it"),
        "period": Option((int, float), 0.02, "the TPDO1 period, seconds"),
        "stale_periods": Option((int, float), 5, "a reading older than this many periods is stale"),
        "timeout": Option((int, float), 0.5, "seconds to wait for the first TPDO or a command's acknowledgement"),
    }

    def __init__(self, name: str, channel: str, *, interface: str = "socketcan", node_id: int = 5,
                 bitrate: int | None = None, period: float = 0.02, stale_periods: float = 5,
                 timeout: float = 0.5) -> None:
        super().__init__(name)
        if not 1 <= node_id <= 127:
            raise ValueError(f"node_id {node_id} outside 1..127")
        self.interface, self.channel, self.node_id, self.bitrate = interface, channel, int(node_id), bitrate
        self.period, self.stale_periods, self.timeout = float(period), float(stale_periods), float(timeout)
        self._bus = None
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._cond = threading.Condition()
        self._latest: tuple[float, WeightPdo | ProtocolError] | None = None
        self._bus_error: HalError | None = None
        self.restarts = 0  # NMT starts sent because the node booted again (diagnostics, tests)
        self._seq = int(time.monotonic() * 1000) % 255  # a fresh driver does not reuse the last sequence

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> "CANopenScale":
        kw = {k: options[k] for k in cls.OPTIONS if k in options and options[k] is not None and k != "channel"}
        return cls(name, options["channel"], **kw)

    @property
    def max_age(self) -> float:
        return self.stale_periods * self.period

    # -- transport --------------------------------------------------------------------
    def _send(self, operation: str, arbitration_id: int, data: bytes) -> None:
        import can

        if self._bus is None:
            raise DeviceDisconnected(self.name, operation, "CAN bus not open")
        try:
            self._bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False),
                           timeout=self.timeout)
        except can.CanError as exc:
            raise DeviceDisconnected(self.name, operation, f"CAN send failed: {exc}") from exc

    def _receive_loop(self) -> None:
        import can

        tpdo = TPDO1 + self.node_id
        while self._running.is_set():
            try:
                msg = self._bus.recv(timeout=0.05)
            except (can.CanError, OSError, ValueError) as exc:
                self._fail_bus(DeviceDisconnected(self.name, "receive", f"CAN receive failed: {exc}"))
                return
            if msg is None or msg.is_extended_id or msg.is_remote_frame:
                continue
            if self._is_boot_up(msg):
                if not self._restart_node():
                    return
                continue
            if msg.arbitration_id != tpdo:
                continue
            try:
                value: WeightPdo | ProtocolError = parse_tpdo(msg.data, self.name, "reading")
            except ProtocolError as exc:
                value = exc
            with self._cond:
                self._latest = (time.monotonic(), value)
                self._cond.notify_all()

    def _is_boot_up(self, msg) -> bool:
        return msg.arbitration_id == HEARTBEAT + self.node_id and bytes(msg.data) == bytes([BOOT_UP])

    def _restart_node(self) -> bool:
        """The node rebooted and waits pre-operational: start it again (NMT start), as the
        NMT master does on a boot-up. False (bus error recorded) if the bus refused the frame."""
        self.restarts += 1
        try:
            self._send("restart", NMT, bytes([NMT_START, self.node_id]))
        except DeviceDisconnected as exc:
            self._fail_bus(exc)
            return False
        return True

    def _fail_bus(self, error: HalError) -> None:
        with self._cond:
            self._bus_error = error
            self._cond.notify_all()

    def _wait_for(self, operation: str, accept, what: str) -> WeightPdo:
        deadline = time.monotonic() + self.timeout
        with self._cond:
            while True:
                if self._bus_error is not None:
                    raise self._bus_error
                if self._latest is not None and isinstance(self._latest[1], WeightPdo) and accept(*self._latest):
                    return self._latest[1]
                left = deadline - time.monotonic()
                if left <= 0:
                    raise DeviceTimeout(self.name, operation, f"no {what} within {self.timeout:.2f} s")
                self._cond.wait(left)

    # -- lifecycle --------------------------------------------------------------------
    def _on_configure(self) -> None:
        import can

        kwargs: dict[str, Any] = {"interface": self.interface, "channel": self.channel, "ignore_config": True}
        if self.bitrate is not None:
            kwargs["bitrate"] = self.bitrate
        try:
            self._bus = can.Bus(**kwargs)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise DeviceDisconnected(self.name, "configure",
                                     f"cannot open CAN {self.interface}:{self.channel}: {exc}") from exc
        self._latest, self._bus_error = None, None
        self._running.set()
        self._thread = threading.Thread(target=self._receive_loop, name=f"canopen-{self.name}", daemon=True)
        self._thread.start()
        self._send("configure", NMT, bytes([NMT_START, self.node_id]))
        self._wait_for("configure", lambda t, pdo: True, f"TPDO1 (0x{TPDO1 + self.node_id:03X}) from node {self.node_id}")

    def _on_close(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        bus, self._bus = self._bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:
                pass

    # -- role hooks -------------------------------------------------------------------
    def latest(self) -> tuple[float, WeightPdo | ProtocolError] | None:
        with self._cond:
            return self._latest

    def _reading(self) -> ScaleReading:
        with self._cond:
            if self._bus_error is not None:
                raise self._bus_error
            latest = self._latest
        if latest is None:
            raise DeviceTimeout(self.name, "reading", "no TPDO received yet")
        if time.monotonic() - latest[0] > self.max_age:
            latest = self._fresh(latest)
        t, value = latest
        check_fresh(self.name, "reading", t, time.monotonic(), self.max_age)
        if isinstance(value, ProtocolError):
            raise value
        if value.status & SENSOR_ERROR:
            raise DeviceFault(self.name, "reading", "load cell reports a sensor error")
        if value.status & OVER_RANGE:
            raise DeviceFault(self.name, "reading", "load cell over range")
        if value.status & UNDER_RANGE:
            raise DeviceFault(self.name, "reading", "load cell under range")
        return ScaleReading(value.grams, value.stable, t)

    def _fresh(self, latest: tuple[float, WeightPdo | ProtocolError]) -> tuple[float, WeightPdo | ProtocolError]:
        """A reading gone stale gets up to `timeout` for the next TPDO: a frame or two missed
        (a loaded bus, a busy host) is not a fault; a node silent that long is (stale)."""
        deadline = time.monotonic() + self.timeout
        with self._cond:
            while self._latest is latest or self._latest is None:
                left = deadline - time.monotonic()
                if left <= 0 or self._bus_error is not None:
                    break
                self._cond.wait(left)
            return self._latest if self._latest is not None else latest

    def _command(self, operation: str, command: int) -> None:
        self._seq = (self._seq + 1) % 256 or 1
        seq = self._seq
        sent = time.monotonic()
        self._send(operation, RPDO1 + self.node_id, command_pdo(command, seq))
        self._wait_for(operation, lambda t, pdo: t > sent and pdo.ack == seq, f"acknowledgement of command {command:#04x}")

    def _tare(self) -> None:
        self._command("tare", TARE)

    def _zero(self) -> None:
        self._command("zero", ZERO)
