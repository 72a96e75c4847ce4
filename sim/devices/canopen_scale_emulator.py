"""A CANopen load cell on python-can (the `virtual` interface in tests), 11-bit ids.

The layout of docs/protocols/canopen-scale.md (CiA 301 predefined connection set):

    NMT       0x000          [cs, node]   0x01 start, 0x02 stop, 0x80 pre-operational, 0x81 reset
    heartbeat 0x700 + node   [state]      0x00 boot-up, 0x7F pre-operational, 0x05 operational, 0x04 stopped
    TPDO1     0x180 + node   float32 LE net weight (g) | status | ack   every `period` s when operational
    RPDO1     0x200 + node   command | sequence                          0x01 tare, 0x02 zero, 0x03 clear tare
    SDO       0x600 + node   request  -> 0x580 + node response            expedited transfers only

Status bits: 0 stable, 1 over range, 2 under range, 3 net (a tare is set), 7 sensor error.
`ack` echoes the sequence byte of the last RPDO1 executed.

The SDO server (CiA 301 makes one mandatory) serves the object dictionary's mandatory
entries, in pre-operational and operational (not stopped): 0x1000 device type (UNSIGNED32,
read only), 0x1001 error register (UNSIGNED8, ro), 0x1017 producer heartbeat time
(UNSIGNED16 ms, rw: the heartbeat period; 0 turns it off), 0x1018 identity (sub 0 = 4
entries, 1 vendor id, 2 product code, 3 revision, 4 serial number; UNSIGNED32, ro).
Expedited transfers only: every object fits in 4 bytes, so no segmented or block
transfer is needed; those requests are aborted 0x05040001. Aborts as CiA 301 lists them:
0x06020000 object does not exist, 0x06090011 sub-index does not exist, 0x06010002 write
to a read-only object, 0x06070010 length of the data does not match. Frames other than
8 bytes are not SDO requests: ignored.

`reboot()` power-cycles the node: boot-up message (0x700 + node, [0x00]), then
pre-operational with tare and acknowledgement cleared, until an NMT master starts it again
(operational at once with `autostart`, a self-starting node; NMT reset node does the same).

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
from dataclasses import dataclass
from typing import Protocol

import can

from sim.devices.modbus_server import Faults

NMT = 0x000
TPDO1 = 0x180
RPDO1 = 0x200
SDO_RESPONSE = 0x580
SDO_REQUEST = 0x600
HEARTBEAT = 0x700

STABLE, OVER_RANGE, UNDER_RANGE, NET, SENSOR_ERROR = 0x01, 0x02, 0x04, 0x08, 0x80
TARE, ZERO, CLEAR_TARE = 0x01, 0x02, 0x03

PRE_OPERATIONAL, OPERATIONAL, STOPPED, BOOT_UP = 0x7F, 0x05, 0x04, 0x00

# SDO abort codes (CiA 301, "SDO abort transfer")
ABORT_COMMAND = 0x05040001  # client/server command specifier not valid or unknown
ABORT_READ_ONLY = 0x06010002  # attempt to write a read-only object
ABORT_NO_OBJECT = 0x06020000  # object does not exist in the object dictionary
ABORT_LENGTH = 0x06070010  # data type does not match, length of service parameter does not match
ABORT_NO_SUBINDEX = 0x06090011  # sub-index does not exist

DEVICE_TYPE_CIA404 = 0x00000194  # profile 404 (measuring devices) in the low 16 bits


@dataclass
class Entry:
    """One object dictionary entry: its value, its size in bytes, whether SDO may write it."""

    value: int
    size: int
    writable: bool = False


def sdo_abort(index: int, subindex: int, code: int) -> bytes:
    """An SDO abort transfer frame: 0x80, index LE, sub-index, abort code LE."""
    return struct.pack("<BHBI", 0x80, index, subindex, code)


def sdo_upload_response(index: int, subindex: int, value: int, size: int) -> bytes:
    """An expedited upload response: scs 2, n = 4 - size unused bytes, e = s = 1."""
    command = 0x40 | ((4 - size) << 2) | 0x03
    return struct.pack("<BHB", command, index, subindex) + value.to_bytes(size, "little").ljust(4, b"\x00")


def sdo_download_response(index: int, subindex: int) -> bytes:
    """The confirmation of a download (write): scs 3, the multiplexer, four zero bytes."""
    return struct.pack("<BHBI", 0x60, index, subindex, 0)


class ScaleModel(Protocol):
    def gross_grams(self) -> tuple[float, bool]: ...


class CANopenScaleEmulator:
    def __init__(self, model: ScaleModel | None = None, *, channel: str = "pickfirst-can", interface: str = "virtual",
                 node_id: int = 5, period: float = 0.02, heartbeat: float = 0.5, capacity_g: float = 30000.0,
                 underload_g: float = 100.0, autostart: bool = False, device_type: int = DEVICE_TYPE_CIA404,
                 vendor_id: int = 0x00000000, product_code: int = 0x00000404, revision: int = 0x00010000,
                 serial_number: int = 0x0001E240) -> None:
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
        self.error_register = 0  # 0x1001: bit 0 generic error; tests may set it
        self.identity = (vendor_id, product_code, revision, serial_number)
        self.device_type = device_type
        self._lock = threading.RLock()  # node state, shared by the loop and reboot()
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
            with self._lock:
                if msg is not None and not msg.is_extended_id and not msg.is_remote_frame:
                    self._handle(msg)
                now = time.monotonic()
                if now >= next_hb:
                    if self.heartbeat > 0:
                        self._send(HEARTBEAT + self.node_id, bytes([self.state]))
                    next_hb = now + (self.heartbeat if self.heartbeat > 0 else 0.05)
                if now >= next_pdo:
                    next_pdo = now + self.period + self.faults.delay_s
                    if self.state == OPERATIONAL:
                        self._publish()

    def reboot(self) -> None:
        """Power-cycle the node: it boots (boot-up message), comes up pre-operational with
        its tare and acknowledgement gone, and sends no PDO until an NMT master starts it."""
        with self._lock:
            self._reset_node()

    def _reset_node(self) -> None:
        self.state = OPERATIONAL if self.autostart else PRE_OPERATIONAL  # a self-starting node starts itself
        self.tare_g = None
        self.ack = 0
        self._send(HEARTBEAT + self.node_id, bytes([BOOT_UP]))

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
                self._reset_node()
        elif msg.arbitration_id == SDO_REQUEST + self.node_id and len(data) == 8 and self.state != STOPPED:
            answer = self.sdo_answer(data)
            if answer is not None:
                self._send(SDO_RESPONSE + self.node_id, answer)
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

    # -- SDO server -------------------------------------------------------------------
    def object_dictionary(self) -> dict[int, dict[int, Entry]]:
        """The entries the SDO server serves, as they are now."""
        vendor, product, revision, serial = self.identity
        return {
            0x1000: {0: Entry(self.device_type & 0xFFFFFFFF, 4)},
            0x1001: {0: Entry(self.error_register & 0xFF, 1)},
            0x1017: {0: Entry(int(round(self.heartbeat * 1000)) & 0xFFFF, 2, writable=True)},
            0x1018: {0: Entry(4, 1), 1: Entry(vendor, 4), 2: Entry(product, 4), 3: Entry(revision, 4),
                     4: Entry(serial, 4)},
        }

    def sdo_answer(self, request: bytes) -> bytes | None:
        """The SDO server's answer to one 8-byte request (CiA 301 expedited transfers);
        None for a client's abort, which is not answered."""
        ccs = request[0] >> 5
        index, subindex = struct.unpack_from("<HB", request, 1)
        if ccs == 4:
            return None
        if ccs not in (1, 2):
            return sdo_abort(index, subindex, ABORT_COMMAND)  # segments or blocks: not served
        objects = self.object_dictionary()
        if index not in objects:
            return sdo_abort(index, subindex, ABORT_NO_OBJECT)
        entry = objects[index].get(subindex)
        if entry is None:
            return sdo_abort(index, subindex, ABORT_NO_SUBINDEX)
        if ccs == 2:
            return sdo_upload_response(index, subindex, entry.value, entry.size)
        return self._sdo_download(request, index, subindex, entry)

    def _sdo_download(self, request: bytes, index: int, subindex: int, entry: Entry) -> bytes:
        """An initiate download: expedited only; the size, when given, must be the entry's."""
        if not entry.writable:
            return sdo_abort(index, subindex, ABORT_READ_ONLY)
        expedited, size_given = bool(request[0] & 0x02), bool(request[0] & 0x01)
        if not expedited:
            return sdo_abort(index, subindex, ABORT_COMMAND)
        if size_given and 4 - ((request[0] >> 2) & 0x03) != entry.size:
            return sdo_abort(index, subindex, ABORT_LENGTH)
        value = int.from_bytes(request[4:4 + entry.size], "little")
        self._write_entry(index, value)
        return sdo_download_response(index, subindex)

    def _write_entry(self, index: int, value: int) -> None:
        if index == 0x1017:
            self.heartbeat = value / 1000.0

    # -- TPDO ---------------------------------------------------------------------------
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
