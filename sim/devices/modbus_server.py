"""A serial line on TCP (pyserial's ``socket://``), fault injection, and a Modbus RTU slave.

`SerialLinkServer` listens on a TCP port and speaks raw bytes, as a serial device on a
``socket://HOST:PORT`` URL (RFC 2217-less raw TCP, what pyserial's socket handler
expects). One client at a time, as on a serial line: a new connection replaces the old
one. Subclasses cut requests out of the byte stream (`take_request`) and answer them
(`respond`). `Faults` injects what real links do: delay, garbage before an answer, a
corrupted answer (bad CRC), silence, a disconnect after a request arrived.

`ModbusRtuSlave` is the RTU framing (CRC-16/MODBUS) and FC03/FC04/FC16 over a register
map that subclasses provide. Like a real slave it stays silent on a bad CRC or a frame
for another address. This module is independent of `hal` (the dependency rule): the
emulators reimplement the wire format rather than share the drivers' code, so a test of
one against the other checks both.
"""
from __future__ import annotations

import logging
import socket
import struct
import threading
import time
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
        conn.settimeout(0.1)
        try:
            while self._running.is_set():
                try:
                    chunk = conn.recv(4096)
                except (TimeoutError, socket.timeout):
                    continue
                if not chunk:
                    return
                buf.extend(chunk)
                while True:
                    request = self.take_request(buf)
                    if request is None:
                        break
                    self.requests.append(request)
                    if len(self.requests) > 10000:
                        del self.requests[:5000]
                    if not self._answer(conn, request):
                        return
        except OSError:
            return
        finally:
            conn.close()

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

    def respond(self, request: bytes) -> bytes | None:
        """The answer to `request` (None: stay silent). Called with the state lock held."""
        raise NotImplementedError

    def corrupt(self, response: bytes) -> bytes:
        return response[:-1] + bytes([response[-1] ^ 0xFF])


# ------------------------------------------------------------------------ Modbus RTU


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


class ModbusRtuSlave(SerialLinkServer):
    """An RTU slave answering FC03/FC04 (read) and FC16 (write multiple) on its register map."""

    def __init__(self, slave: int = 9, host: str = "127.0.0.1", port: int = 0) -> None:
        super().__init__(host, port)
        self.slave = slave

    def take_request(self, buf: bytearray) -> bytes | None:
        if len(buf) < 2:
            return None
        function = buf[1]
        if function in (0x03, 0x04, 0x06):
            n = 8
        elif function == 0x10:
            if len(buf) < 7:
                return None
            n = 9 + buf[6]
        else:  # unknown framing: a real slave waits for the line to go quiet and drops it
            buf.clear()
            return None
        if len(buf) < n:
            return None
        frame = bytes(buf[:n])
        del buf[:n]
        return frame

    def respond(self, request: bytes) -> bytes | None:
        if request[0] != self.slave or crc16(request[:-2]) != struct.unpack("<H", request[-2:])[0]:
            return None  # not for us, or damaged: RTU slaves stay silent
        function = request[1]
        if function in (0x03, 0x04):
            address, count = struct.unpack(">HH", request[2:6])
            values = self.read_registers(function, address, count)
            if isinstance(values, int):
                return self.exception(function, values)
            data = b"".join(struct.pack(">H", v & 0xFFFF) for v in values)
            return with_crc(bytes([self.slave, function, len(data)]) + data)
        if function == 0x10:
            address, count, nbytes = struct.unpack(">HHB", request[2:7])
            if nbytes != 2 * count:
                return self.exception(function, 0x03)
            values = [int.from_bytes(request[7 + 2 * i: 9 + 2 * i], "big") for i in range(count)]
            code = self.write_registers(address, values)
            if code:
                return self.exception(function, code)
            return with_crc(request[:6])
        return self.exception(function, 0x01)

    def exception(self, function: int, code: int) -> bytes:
        return with_crc(bytes([self.slave, function | 0x80, code]))

    # register map, for subclasses: return an exception code (int) to refuse
    def read_registers(self, function: int, address: int, count: int) -> list[int] | int:
        return 0x02

    def write_registers(self, address: int, values: list[int]) -> int | None:
        return 0x02


def regs_to_bytes(values: list[int]) -> bytes:
    return b"".join(struct.pack(">H", v & 0xFFFF) for v in values)


def bytes_to_regs(data: bytes) -> list[int]:
    return [int.from_bytes(data[i:i + 2], "big") for i in range(0, len(data), 2)]


class RobotiqRegisterSlave(ModbusRtuSlave):
    """Robotiq's register map, shared by the 2F grippers and the EPick: 8 output registers
    written from 1000 (FC16), 8 input registers read from 2000 (FC03/FC04), and FC03 reads
    the outputs back. Subclasses act on writes and say their status in `status_bytes()`."""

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

    def read_registers(self, function: int, address: int, count: int) -> list[int] | int:
        if self.INPUT_BASE <= address and address + count <= self.INPUT_BASE + self.N_REGISTERS:
            regs = bytes_to_regs(self.status_bytes())
            return regs[address - self.INPUT_BASE: address - self.INPUT_BASE + count]
        if function == 0x03 and self.output_start(address, count) is not None:
            regs = bytes_to_regs(bytes(self.output))
            return regs[address - self.OUTPUT_BASE: address - self.OUTPUT_BASE + count]
        return 0x02  # illegal data address
