"""A serial line on TCP (pyserial's ``socket://``), fault injection, and a Modbus RTU slave.

`SerialLinkServer` listens on a TCP port and speaks raw bytes, as a serial device on a
``socket://HOST:PORT`` URL (RFC 2217-less raw TCP, what pyserial's socket handler
expects). One client at a time, as on a serial line: a new connection replaces the old
one. Subclasses cut requests out of the byte stream (`take_request`) and answer them
(`respond`). `Faults` injects what real links do: delay, garbage before an answer, a
corrupted answer (bad CRC), silence, a disconnect after a request arrived.

`ModbusRtuSlave` is the RTU framing (CRC-16/MODBUS) and FC03/FC04/FC16/FC23 over a
register map that subclasses provide. Like a real slave it stays silent on a bad CRC or a
frame for another address, and answers exception 01 (illegal function) for a function
code it does not implement. This module is independent of `hal` (the dependency rule): the
emulators reimplement the wire format rather than share the drivers' code, so a test of
one against the other checks both.
"""
from __future__ import annotations

import logging
import socket
import struct
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

FAULT_KINDS = ("garbage", "bad_crc", "silence", "disconnect", "truncate")


@dataclass
class Faults:
    """What to do wrong, and how often. Thread-safe; emulators consult it per answer.

    delay_s: added before every answer. `inject(kind, times)`: the next `times` answers
    get the fault: "garbage" (bytes `garbage` sent before the answer), "bad_crc" (last
    byte of the answer flipped), "silence" (no answer), "disconnect" (the connection is
    closed once the request is in, before any answer), "truncate" (half an answer, then
    silence).
    """

    delay_s: float = 0.0
    garbage: bytes = b"\x00\xff\x13\x37"
    pending: dict[str, int] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def inject(self, kind: str, times: int = 1) -> None:
        if kind not in FAULT_KINDS and kind not in self.extra_kinds():
            raise ValueError(f"unknown fault {kind!r}; known: {', '.join(FAULT_KINDS + self.extra_kinds())}")
        with self._lock:
            self.pending[kind] = self.pending.get(kind, 0) + int(times)

    def take(self, kind: str) -> bool:
        """True (and one fewer pending) if `kind` is due now."""
        with self._lock:
            n = self.pending.get(kind, 0)
            if n <= 0:
                return False
            self.pending[kind] = n - 1
            return True

    def clear(self) -> None:
        with self._lock:
            self.pending.clear()
        self.delay_s = 0.0

    @staticmethod
    def extra_kinds() -> tuple[str, ...]:
        return ("busy", "error", "stale", "overload", "underload")


class SerialLinkServer:
    """A byte-stream device on 127.0.0.1:<ephemeral port>, for pyserial's socket:// URLs."""

    QUIET_S = 0.1  # how long the line must stay quiet before `take_quiet_request` is asked

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self.host = host
        self.port = port
        self.faults = Faults()
        self.requests: list[bytes] = []  # the requests seen (the last 5000 to 10000), for tests
        self._sock: socket.socket | None = None
        self._client: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._state_lock = threading.RLock()  # device state, shared by connection threads

    # -- lifecycle --------------------------------------------------------------------
    @property
    def url(self) -> str:
        """The pyserial URL a driver opens: ``socket://127.0.0.1:PORT``."""
        return f"socket://{self.host}:{self.port}"

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) it listens on; the port is known once started (0 = ephemeral)."""
        return self.host, self.port

    def start(self) -> "SerialLinkServer":
        if self._running.is_set():
            return self
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((self.host, self.port))
        sock.listen(4)
        sock.settimeout(0.1)
        self._sock = sock
        self.port = sock.getsockname()[1]
        self._running.set()
        self._thread = threading.Thread(target=self._accept_loop, name=f"{type(self).__name__}:{self.port}",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._running.clear()
        self.drop_client()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> "SerialLinkServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def drop_client(self) -> None:
        """Close the current connection (the cable pulled)."""
        client, self._client = self._client, None
        if client is not None:
            try:
                client.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            client.close()

    # -- serving ----------------------------------------------------------------------
    def _accept_loop(self) -> None:
        while self._running.is_set():
            try:
                conn, _ = self._sock.accept()  # type: ignore[union-attr]
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                break
            self.drop_client()
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._client = conn
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        buf = bytearray()
        try:
            while self._running.is_set():
                conn.settimeout(self.QUIET_S if buf else 0.1)
                try:
                    chunk = conn.recv(4096)
                except (TimeoutError, socket.timeout):
                    if buf and not self._take_all(conn, [self.take_quiet_request(buf)]):
                        return
                    continue
                if not chunk:
                    return
                buf.extend(chunk)
                if not self._take_all(conn, iter(lambda: self.take_request(buf), None)):
                    return
        except OSError:
            return
        finally:
            conn.close()

    def _take_all(self, conn: socket.socket, requests: Iterable[bytes | None]) -> bool:
        """Record and answer each request; False once the connection is gone."""
        for request in requests:
            if request is None:
                continue
            self.requests.append(request)
            if len(self.requests) > 10000:
                del self.requests[:5000]
            if not self._answer(conn, request):
                return False
        return True

    def _answer(self, conn: socket.socket, request: bytes) -> bool:
        f = self.faults
        if f.take("disconnect"):
            log.info("%s: injected disconnect after request %r", type(self).__name__, request)
            conn.close()
            return False
        with self._state_lock:
            response = self.respond(request)
        if response is None or f.take("silence"):
            return True
        if f.delay_s > 0:
            time.sleep(f.delay_s)
        if f.take("bad_crc"):
            response = self.corrupt(response)
        if f.take("truncate"):
            response = response[: max(1, len(response) // 2)]
        if f.take("garbage"):
            response = f.garbage + response
        conn.sendall(response)
        return True

    # -- for subclasses ---------------------------------------------------------------
    def take_request(self, buf: bytearray) -> bytes | None:
        """Remove one complete request from the front of `buf`, or None if none yet."""
        raise NotImplementedError

    def take_quiet_request(self, buf: bytearray) -> bytes | None:
        """Called when bytes have waited `QUIET_S` with no more coming: what a device makes
        of a line that went quiet (None: keep waiting for the rest, as a line protocol does)."""
        return None

    def respond(self, request: bytes) -> bytes | None:
        """The answer to `request` (None: stay silent). Called with the state lock held."""
        raise NotImplementedError

    def corrupt(self, response: bytes) -> bytes:
        return response[:-1] + bytes([response[-1] ^ 0xFF])


# ------------------------------------------------------------------------ Modbus RTU

ILLEGAL_FUNCTION, ILLEGAL_DATA_ADDRESS, ILLEGAL_DATA_VALUE = 0x01, 0x02, 0x03

READ_HOLDING, READ_INPUT, WRITE_MULTIPLE, READ_WRITE_MULTIPLE = 0x03, 0x04, 0x10, 0x17

# Request lengths of the public function codes (Modbus Application Protocol V1.1b3,
# section 6), so that a frame is cut as soon as it is in, whether the slave implements
# the function or not: a fixed length, or the offset of the byte count N (the request is
# then offset + 1 + N data bytes + 2 CRC bytes long).
_FIXED_LENGTH = {0x01: 8, 0x02: 8, 0x03: 8, 0x04: 8, 0x05: 8, 0x06: 8, 0x07: 4, 0x08: 8, 0x0B: 4,
                 0x0C: 4, 0x11: 4, 0x16: 10, 0x18: 6, 0x2B: 7}
_COUNTED_LENGTH = {0x0F: 6, 0x10: 6, 0x14: 2, 0x15: 2, 0x17: 10}  # offset of the byte count

MIN_FRAME = 4  # address, function, CRC: anything shorter is noise on the line


def crc16(data: bytes) -> int:
    """CRC-16/MODBUS (reflected 0xA001, init 0xFFFF)."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def with_crc(body: bytes) -> bytes:
    return bytes(body) + struct.pack("<H", crc16(body))


def crc_ok(frame: bytes) -> bool:
    return len(frame) >= MIN_FRAME and crc16(frame[:-2]) == struct.unpack("<H", frame[-2:])[0]


def request_length(buf: bytes) -> int | None:
    """Length of the RTU request at the front of `buf`, from its function code; None while
    the bytes that tell it are not in yet, or for a function code whose framing is not
    public (such a frame ends where the line goes quiet, as every RTU frame does)."""
    if len(buf) < 2:
        return None
    function = buf[1]
    if function in _FIXED_LENGTH:
        return _FIXED_LENGTH[function]
    offset = _COUNTED_LENGTH.get(function)
    if offset is None or len(buf) <= offset:
        return None
    return offset + 1 + buf[offset] + 2


class ModbusRtuSlave(SerialLinkServer):
    """An RTU slave answering FC03/FC04 (read), FC16 (write multiple) and FC23 (read/write
    multiple) on the register map its subclass provides, as the Modbus Application Protocol
    says a server does: an exception 01 (illegal function) for any function code it does not
    implement, 03 (illegal data value) for a quantity out of range or a byte count that does
    not match, checked before 02 (illegal data address) for registers it does not have.

    Frames are cut by the function code's length, or where the line goes quiet (the RTU
    t3.5 silence; `QUIET_S` over TCP) for function codes of unknown length and for partial
    frames, which then fail their CRC and are dropped, as a slave resynchronises on a gap.
    Subclasses narrow `FUNCTIONS` to what their device implements.
    """

    FUNCTIONS: frozenset[int] = frozenset({READ_HOLDING, READ_INPUT, WRITE_MULTIPLE, READ_WRITE_MULTIPLE})
    QUIET_S = 0.05  # a serial line's 3.5-character gap, as long as a loaded test machine needs

    def __init__(self, slave: int = 9, host: str = "127.0.0.1", port: int = 0) -> None:
        super().__init__(host, port)
        self.slave = slave

    # -- framing ----------------------------------------------------------------------
    def take_request(self, buf: bytearray) -> bytes | None:
        n = request_length(buf)
        if n is None or len(buf) < n:
            return None
        frame = bytes(buf[:n])
        del buf[:n]
        return frame

    def take_quiet_request(self, buf: bytearray) -> bytes | None:
        """The line went quiet: what is in the buffer is one frame (too short: noise)."""
        frame = bytes(buf)
        buf.clear()
        return frame if len(frame) >= MIN_FRAME else None

    # -- answers ----------------------------------------------------------------------
    def respond(self, request: bytes) -> bytes | None:
        if not crc_ok(request) or request[0] != self.slave:
            return None  # damaged, or not for us: RTU slaves stay silent
        function = request[1]
        if function not in self.FUNCTIONS:
            return self.exception(function, ILLEGAL_FUNCTION)
        if request_length(request) != len(request):
            return None  # frames run together or cut short: no request a slave could parse
        handler = {READ_HOLDING: self._read, READ_INPUT: self._read, WRITE_MULTIPLE: self._write,
                   READ_WRITE_MULTIPLE: self._read_write}[function]
        return handler(request)

    def _read(self, request: bytes) -> bytes:
        """FC03 / FC04: quantity 1..125 (else 03), then the registers (or the map's refusal)."""
        function = request[1]
        address, count = struct.unpack(">HH", request[2:6])
        if not 1 <= count <= 0x7D:
            return self.exception(function, ILLEGAL_DATA_VALUE)
        return self._registers_answer(function, function, address, count)

    def _write(self, request: bytes) -> bytes:
        """FC16: quantity 1..123 and byte count = 2 x quantity (else 03); the echo of the header."""
        address, count, nbytes = struct.unpack(">HHB", request[2:7])
        if not 1 <= count <= 0x7B or nbytes != 2 * count:
            return self.exception(WRITE_MULTIPLE, ILLEGAL_DATA_VALUE)
        code = self.write_registers(address, bytes_to_regs(request[7:7 + nbytes]))
        if code:
            return self.exception(WRITE_MULTIPLE, code)
        return with_crc(request[:6])

    def _read_write(self, request: bytes) -> bytes:
        """FC23: the write is done before the read (the specification's order); both ranges
        are checked first, so a refused request changes nothing."""
        read_address, read_count, write_address, write_count, nbytes = struct.unpack(">HHHHB", request[2:11])
        if not 1 <= read_count <= 0x7D or not 1 <= write_count <= 0x79 or nbytes != 2 * write_count:
            return self.exception(READ_WRITE_MULTIPLE, ILLEGAL_DATA_VALUE)
        if not self.readable(READ_WRITE_MULTIPLE, read_address, read_count):
            return self.exception(READ_WRITE_MULTIPLE, ILLEGAL_DATA_ADDRESS)
        code = self.write_registers(write_address, bytes_to_regs(request[11:11 + nbytes]))
        if code:
            return self.exception(READ_WRITE_MULTIPLE, code)
        return self._registers_answer(READ_WRITE_MULTIPLE, READ_WRITE_MULTIPLE, read_address, read_count)

    def _registers_answer(self, function: int, map_function: int, address: int, count: int) -> bytes:
        values = self.read_registers(map_function, address, count)
        if isinstance(values, int):
            return self.exception(function, values)
        data = regs_to_bytes(values)
        return with_crc(bytes([self.slave, function, len(data)]) + data)

    def exception(self, function: int, code: int) -> bytes:
        """An exception response: the function code with its high bit set, the code, the CRC."""
        return with_crc(bytes([self.slave, (function | 0x80) & 0xFF, code]))

    # register map, for subclasses: return an exception code (int) to refuse
    def readable(self, function: int, address: int, count: int) -> bool:
        """Whether a read of `count` registers at `address` would be served (FC23 asks first)."""
        return not isinstance(self.read_registers(function, address, count), int)

    def read_registers(self, function: int, address: int, count: int) -> list[int] | int:
        return ILLEGAL_DATA_ADDRESS

    def write_registers(self, address: int, values: list[int]) -> int | None:
        return ILLEGAL_DATA_ADDRESS


def regs_to_bytes(values: list[int]) -> bytes:
    return b"".join(struct.pack(">H", v & 0xFFFF) for v in values)


def bytes_to_regs(data: bytes) -> list[int]:
    return [int.from_bytes(data[i:i + 2], "big") for i in range(0, len(data), 2)]


class RobotiqRegisterSlave(ModbusRtuSlave):
    """Robotiq's register map, shared by the 2F grippers and the EPick: 8 output registers
    written from 1000 (FC16, FC23), 8 input registers read from 2000 (FC03/FC04/FC23), and
    FC03 / FC23 read the outputs back. The function codes are those of the manuals' section
    4.7 (FC03, FC04, FC16, FC23); any other gets exception 01. Subclasses act on writes and
    say their status in `status_bytes()`."""

    FUNCTIONS = frozenset({READ_HOLDING, READ_INPUT, WRITE_MULTIPLE, READ_WRITE_MULTIPLE})
    OUTPUT_BASE = 1000
    INPUT_BASE = 2000
    N_REGISTERS = 8  # 16 bytes each way

    def __init__(self, slave: int = 9, host: str = "127.0.0.1", port: int = 0) -> None:
        super().__init__(slave, host, port)
        self.output = bytearray(2 * self.N_REGISTERS)

    @property
    def rACT(self) -> bool:
        return bool(self.output[0] & 0x01)

    @property
    def rGTO(self) -> bool:
        return bool(self.output[0] & 0x08)

    def status_bytes(self) -> bytes:
        raise NotImplementedError

    def output_start(self, address: int, count: int) -> int | None:
        """Index of the first output register a write of `count` at `address` covers, or None."""
        start = address - self.OUTPUT_BASE
        return start if 0 <= start and start + count <= self.N_REGISTERS else None

    def _in_inputs(self, address: int, count: int) -> bool:
        return self.INPUT_BASE <= address and address + count <= self.INPUT_BASE + self.N_REGISTERS

    def _outputs_readable(self, function: int, address: int, count: int) -> bool:
        return function in (READ_HOLDING, READ_WRITE_MULTIPLE) and self.output_start(address, count) is not None

    def readable(self, function: int, address: int, count: int) -> bool:
        """Decided from the addresses alone: asking must not tick the device's state."""
        return self._in_inputs(address, count) or self._outputs_readable(function, address, count)

    def read_registers(self, function: int, address: int, count: int) -> list[int] | int:
        if self._in_inputs(address, count):
            regs = bytes_to_regs(self.status_bytes())
            return regs[address - self.INPUT_BASE: address - self.INPUT_BASE + count]
        if self._outputs_readable(function, address, count):
            regs = bytes_to_regs(bytes(self.output))
            return regs[address - self.OUTPUT_BASE: address - self.OUTPUT_BASE + count]
        return ILLEGAL_DATA_ADDRESS
