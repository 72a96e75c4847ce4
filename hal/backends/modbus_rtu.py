"""Modbus RTU framing over pyserial, shared by the Robotiq 2F and EPick drivers.

An RTU frame is ``slave | function | data | CRC`` with the CRC-16/MODBUS (poly 0xA001
reflected, init 0xFFFF) appended low byte first (Modbus over Serial Line V1.02, 2.5.1.2).
Only what the Robotiq grippers use is built: FC03/FC04 (read holding / input registers)
and FC16 (write multiple registers). Every parser raises nothing but `ProtocolError`.

`ModbusRtuLink` owns one pyserial port opened from a URL (``/dev/ttyUSB0``,
``socket://127.0.0.1:PORT``, ``loop://``): each transaction has a deadline, library
errors become HAL errors naming the device and the operation, and after a timeout or a
frame that does not parse the port is reopened before the next transaction, so a late
answer can never be taken for the next one.
"""
from __future__ import annotations

import struct
import time
from collections.abc import Callable
from typing import TypeVar

from hal.errors import DeviceDisconnected, DeviceTimeout, HalError, ProtocolError

T = TypeVar("T")

READ_HOLDING = 0x03
READ_INPUT = 0x04
WRITE_MULTIPLE = 0x10

EXCEPTION_NAMES = {
    0x01: "illegal function",
    0x02: "illegal data address",
    0x03: "illegal data value",
    0x04: "slave device failure",
    0x05: "acknowledge",
    0x06: "slave device busy",
}


def crc16(data: bytes) -> int:
    """CRC-16/MODBUS of `data` (check value of b"123456789" is 0x4B37)."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def with_crc(body: bytes) -> bytes:
    """`body` with its CRC appended, low byte first."""
    return bytes(body) + struct.pack("<H", crc16(body))


def crc_ok(frame: bytes) -> bool:
    return len(frame) >= 4 and crc16(frame[:-2]) == struct.unpack("<H", frame[-2:])[0]


# -- requests --------------------------------------------------------------------


def read_registers_request(slave: int, function: int, address: int, count: int) -> bytes:
    if function not in (READ_HOLDING, READ_INPUT):
        raise ValueError(f"function {function} is not a register read")
    if not 1 <= count <= 125:
        raise ValueError(f"register count {count} outside 1..125")
    return with_crc(struct.pack(">BBHH", slave, function, address, count))


def write_registers_request(slave: int, address: int, values: list[int] | tuple[int, ...]) -> bytes:
    if not 1 <= len(values) <= 123:
        raise ValueError(f"register count {len(values)} outside 1..123")
    if any(not 0 <= v <= 0xFFFF for v in values):
        raise ValueError(f"register values {values} are not 16-bit")
    body = struct.pack(">BBHHB", slave, WRITE_MULTIPLE, address, len(values), 2 * len(values))
    return with_crc(body + b"".join(struct.pack(">H", v) for v in values))


def bytes_to_registers(data: bytes) -> list[int]:
    """Big-endian 16-bit registers from an even number of bytes (byte 0 = high byte of the first)."""
    if len(data) % 2:
        raise ValueError("odd number of bytes")
    return [int.from_bytes(data[i:i + 2], "big") for i in range(0, len(data), 2)]


def registers_to_bytes(registers: list[int] | tuple[int, ...]) -> bytes:
    return b"".join(struct.pack(">H", r & 0xFFFF) for r in registers)


# -- responses -------------------------------------------------------------------


def expected_response_length(request: bytes) -> int:
    """Length of the normal response to `request` (an exception response is 5 bytes)."""
    function = request[1]
    if function in (READ_HOLDING, READ_INPUT):
        return 5 + 2 * int.from_bytes(request[4:6], "big")
    if function == WRITE_MULTIPLE:
        return 8
    raise ValueError(f"function {function} not supported")


def parse_response(device: str, operation: str, request: bytes, frame: bytes) -> bytes | list[int]:
    """Check `frame` answers `request`: registers read (FC03/04) or the echo of a write (FC16).

    Raises ProtocolError for anything else: wrong slave or function, bad CRC, wrong
    length, an exception response, an echo that does not match.
    """
    def bad(detail: str) -> ProtocolError:
        return ProtocolError(device, operation, f"{detail} (frame {frame.hex(' ') or 'empty'})")

    frame = bytes(frame)
    if len(frame) < 5:
        raise bad("short frame")
    if not crc_ok(frame):
        raise bad("bad CRC")
    slave, function = frame[0], frame[1]
    if slave != request[0]:
        raise bad(f"answer from slave {slave}, expected {request[0]}")
    if function == request[1] | 0x80:
        code = frame[2]
        if len(frame) != 5:
            raise bad("exception response of wrong length")
        raise bad(f"exception {code:#04x} ({EXCEPTION_NAMES.get(code, 'unknown')})")
    if function != request[1]:
        raise bad(f"function {function:#04x}, expected {request[1]:#04x}")
    if function in (READ_HOLDING, READ_INPUT):
        count = int.from_bytes(request[4:6], "big")
        if frame[2] != 2 * count or len(frame) != 5 + 2 * count:
            raise bad(f"byte count {frame[2]} / length {len(frame)}, expected {2 * count} registers' worth")
        return bytes_to_registers(frame[3:-2])
    if function == WRITE_MULTIPLE:
        if len(frame) != 8 or frame[2:6] != request[2:6]:
            raise bad("write echo does not match the request")
        return frame[:-2]
    raise bad(f"function {function:#04x} not supported")


def response_length_from_header(header: bytes, request: bytes) -> int:
    """Full frame length once the first 3 bytes of a response are in."""
    if header[1] & 0x80:
        return 5
    if header[1] in (READ_HOLDING, READ_INPUT):
        return 5 + header[2]
    return expected_response_length(request)


# -- the link --------------------------------------------------------------------


def open_serial(url: str, baudrate: int, timeout: float):
    """A pyserial port from a URL, 8N1, as `serial.serial_for_url` intends."""
    import serial  # pyserial: imported here so that looking up another backend never needs it

    return serial.serial_for_url(url, baudrate=baudrate, bytesize=8, parity="N", stopbits=1,
                                 timeout=timeout, write_timeout=timeout)


def translate_serial_errors(device: str, operation: str, fn: Callable[[], T]) -> T:
    """Run `fn`, turning pyserial / OS errors into HAL errors."""
    import serial

    try:
        return fn()
    except HalError:
        raise
    except serial.SerialTimeoutException as exc:
        raise DeviceTimeout(device, operation, f"write timed out: {exc}") from exc
    except (serial.SerialException, OSError) as exc:
        raise DeviceDisconnected(device, operation, f"serial link: {exc}") from exc


def read_exactly(port, n: int, deadline: float, device: str, operation: str, what: str) -> bytes:
    """Read `n` bytes before `deadline` (time.monotonic) or raise DeviceTimeout."""
    data = bytearray()
    while len(data) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        port.timeout = left
        chunk = port.read(n - len(data))
        if not chunk:
            break
        data.extend(chunk)
    if len(data) < n:
        got = f"; got {bytes(data).hex(' ')}" if data else ""
        raise DeviceTimeout(device, operation, f"no complete {what} within the timeout{got}")
    return bytes(data)


class ModbusRtuLink:
    """One Modbus RTU master on a pyserial URL, for one slave."""

    def __init__(self, device: str, url: str, slave: int, baudrate: int = 115200, timeout: float = 0.5,
                 opener: Callable[[str, int, float], object] = open_serial) -> None:
        self.device = device
        self.url = url
        self.slave = int(slave)
        self.baudrate = int(baudrate)
        self.timeout = float(timeout)
        self._opener = opener
        self._port = None
        self._resync = False

    # -- transport ------------------------------------------------------------------
    @property
    def is_open(self) -> bool:
        return self._port is not None

    def open(self, operation: str = "configure") -> None:
        self.close()
        self._port = translate_serial_errors(self.device, operation,
                                             lambda: self._opener(self.url, self.baudrate, self.timeout))
        self._resync = False

    def close(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except Exception:  # closing a port already gone must not raise
                pass

    # -- transactions ---------------------------------------------------------------
    def transact(self, operation: str, request: bytes) -> bytes | list[int]:
        """Send `request`, read and check its response within the timeout."""
        if self._port is None or self._resync:
            self.open(operation)
        port = self._port
        deadline = time.monotonic() + self.timeout

        def run() -> bytes:
            port.reset_input_buffer()
            port.write(request)
            header = read_exactly(port, 3, deadline, self.device, operation, "response")
            n = response_length_from_header(header, request)
            return header + read_exactly(port, n - 3, deadline, self.device, operation, "response")

        try:
            frame = translate_serial_errors(self.device, operation, run)
            return parse_response(self.device, operation, request, frame)
        except (DeviceTimeout, ProtocolError):
            self._resync = True  # a late or misaligned answer must not meet the next request
            raise
        except DeviceDisconnected:
            self.close()
            raise

    def read_registers(self, operation: str, address: int, count: int, function: int = READ_INPUT) -> list[int]:
        out = self.transact(operation, read_registers_request(self.slave, function, address, count))
        assert isinstance(out, list)
        return out

    def write_registers(self, operation: str, address: int, values: list[int]) -> None:
        self.transact(operation, write_registers_request(self.slave, address, values))
