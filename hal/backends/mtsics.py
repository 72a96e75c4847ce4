"""Mettler Toledo balances and weigh modules over MT-SICS on a serial line (`backend = "mtsics"`).

Protocol (MT-SICS reference manual, level 0/1 commands; docs/protocols/mt-sics.md):
ASCII commands and responses, each ended by CR LF, default 9600 8N1.

    S   -> "S S      100.00 g"   stable net weight   ("S I" not executable, "S +"/"S -" over/underload)
    SI  -> "S S ..." or "S D ..." immediately, stable or dynamic
    Z   -> "Z A" zeroed           ("Z I" not executable, "Z +"/"Z -" upper/lower limit exceeded)
    T   -> "T S   tare g"         ("T I", "T +", "T -")
    @   -> 'I4 A "serial"'        reset (tare cleared), answers with the serial number
    any -> "ES" syntax error, "ET" transmission error, "EL" logical error

Weights come back in grams whatever the balance's unit (g, kg, mg, lb, oz converted).
Every parser raises nothing but ProtocolError; the balance's own refusals ("I", "+",
"-") are DeviceFault naming the command.
"""
from __future__ import annotations

import re
import time
from dataclasses import dataclass
from typing import Any

from hal.backends.modbus_rtu import open_serial, translate_serial_errors
from hal.errors import DeviceDisconnected, DeviceFault, DeviceTimeout, ProtocolError
from hal.interfaces import Scale
from hal.registry import BackendContext, Option
from hal.types import ScaleReading

CRLF = b"\r\n"
MAX_LINE = 256

UNITS = {"g": 1.0, "kg": 1000.0, "mg": 0.001, "lb": 453.59237, "oz": 28.349523125, "ct": 0.2}
GENERAL_ERRORS = {
    "ES": "syntax error: the balance did not recognise the command",
    "ET": "transmission error: the balance received a faulty command (parity, overflow)",
    "EL": "logical error: the balance cannot execute the command",
}
STATUS_MEANING = {
    "I": "command not executable (busy, or no stability within the timeout)",
    "+": "overload or upper limit exceeded",
    "-": "underload or lower limit exceeded",
    "L": "logical error (parameter not allowed)",
}

_WEIGHT = re.compile(r"^(?P<id>[A-Z][A-Z0-9]*) (?P<st>[SD]) +(?P<value>[-+]?\d+(?:\.\d*)?) +(?P<unit>[A-Za-z]+)$")
_STATUS = re.compile(r"^(?P<id>[A-Z][A-Z0-9]*) (?P<st>[A-Z+\-])$")
_SERIAL = re.compile(r'^I4 A "(?P<serial>[^"]*)"$')


@dataclass(frozen=True)
class SicsResponse:
    """One decoded response line."""

    id: str  # the response's command identifier ("S", "Z", "T", "I4")
    status: str  # "S"/"D" for weights, "A", "I", "+", "-", ...
    grams: float | None = None
    text: str | None = None  # the quoted value of an I-command


def parse_line(line: bytes, device: str = "scale", operation: str = "parse") -> SicsResponse:
    """Decode one line (with or without its CR LF). ProtocolError for anything else."""
    def bad(detail: str) -> ProtocolError:
        return ProtocolError(device, operation, f"{detail}: {bytes(line)[:80]!r}")

    raw = bytes(line)
    if raw.endswith(CRLF):
        raw = raw[:-2]
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        raise bad("not ASCII") from None
    if any(not (32 <= ord(c) < 127) for c in text):
        raise bad("control character in the response")
    if text in GENERAL_ERRORS:
        raise ProtocolError(device, operation, f"balance answered {text}: {GENERAL_ERRORS[text]}")
    m = _WEIGHT.match(text)
    if m:
        unit = m["unit"]
        if unit not in UNITS:
            raise bad(f"unknown unit {unit!r}")
        try:
            value = float(m["value"])
        except ValueError:
            raise bad("weight is not a number") from None
        return SicsResponse(m["id"], m["st"], grams=value * UNITS[unit])
    m = _SERIAL.match(text)
    if m:
        return SicsResponse("I4", "A", text=m["serial"])
    m = _STATUS.match(text)
    if m:
        return SicsResponse(m["id"], m["st"])
    raise bad("not an MT-SICS response")


def expect(response: SicsResponse, command_id: str, ok: set[str], device: str, operation: str) -> SicsResponse:
    """The response answers `command_id` with an `ok` status, else the balance's refusal as DeviceFault."""
    if response.id != command_id:
        raise ProtocolError(device, operation, f"answer to {response.id!r}, expected {command_id!r}")
    if response.status in ok:
        return response
    meaning = STATUS_MEANING.get(response.status)
    if meaning is None:
        raise ProtocolError(device, operation, f"unexpected status {response.status!r} for {command_id}")
    raise DeviceFault(device, operation, f"balance answered '{response.id} {response.status}': {meaning}")


class SerialLineLink:
    """Request / response lines on a pyserial URL, every read with a deadline."""

    def __init__(self, device: str, url: str, baudrate: int, timeout: float) -> None:
        self.device, self.url, self.baudrate, self.timeout = device, url, int(baudrate), float(timeout)
        self._port = None
        self._resync = False

    def open(self, operation: str) -> None:
        self.close()
        self._port = translate_serial_errors(self.device, operation,
                                             lambda: open_serial(self.url, self.baudrate, self.timeout))
        self._resync = False

    def close(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except Exception:
                pass

    def command(self, operation: str, command: str, timeout: float | None = None) -> SicsResponse:
        if self._port is None or self._resync:
            self.open(operation)
        port = self._port
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)

        def run() -> bytes:
            port.reset_input_buffer()
            port.write(command.encode("ascii") + CRLF)
            line = bytearray()
            while not line.endswith(CRLF):
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                if len(line) >= MAX_LINE:
                    raise ProtocolError(self.device, operation, f"no CR LF in {MAX_LINE} bytes: {bytes(line[:40])!r}")
                port.timeout = left
                chunk = port.read(1)
                if not chunk:
                    break
                line.extend(chunk)
            if not line.endswith(CRLF):
                got = f"; got {bytes(line)!r}" if line else ""
                raise DeviceTimeout(self.device, operation, f"no answer to {command!r} within the timeout{got}")
            return bytes(line)

        try:
            return parse_line(translate_serial_errors(self.device, operation, run), self.device, operation)
        except (DeviceTimeout, ProtocolError):
            self._resync = True
            raise
        except DeviceDisconnected:
            self.close()
            raise


class MTSICSScale(Scale):
    OPTIONS = {
        "port": Option(str, doc="pyserial URL: /dev/ttyUSB0, socket://HOST:PORT"),
        "baudrate": Option(int, 9600, "baud rate (8N1)"),
        "timeout": Option((int, float), 1.0, "seconds to wait for each answer"),
        "command": Option(str, "SI", "weight command: SI (immediate, stable flag) or S (waits for stability)"),
        "stable_timeout": Option((int, float), 3.0, "seconds the balance may take for S, Z and T"),
    }

    def __init__(self, name: str, port: str, *, baudrate: int = 9600, timeout: float = 1.0, command: str = "SI",
                 stable_timeout: float = 3.0) -> None:
        super().__init__(name)
        if command not in ("S", "SI"):
            raise ValueError(f"command must be 'S' or 'SI', got {command!r}")
        self.link = SerialLineLink(name, port, baudrate, timeout)
        self.command = command
        self.stable_timeout = float(stable_timeout)
        self._serial = ""

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> "MTSICSScale":
        kw = {k: options[k] for k in cls.OPTIONS if k in options and options[k] is not None and k != "port"}
        return cls(name, options["port"], **kw)

    @property
    def serial(self) -> str:
        return self._serial

    def _slow(self) -> float:
        return self.link.timeout + self.stable_timeout

    def _ask(self, operation: str, command: str, command_id: str, ok: set[str], slow: bool = False,
             retry: bool = False) -> SicsResponse:
        timeout = self._slow() if slow else None
        try:
            r = self.link.command(operation, command, timeout)
        except DeviceDisconnected:
            if not retry:
                raise
            r = self.link.command(operation, command, timeout)  # a query is safe to repeat on a new link
        return expect(r, command_id, ok, self.name, operation)

    def _on_configure(self) -> None:
        self.link.open("configure")
        r = self._ask("configure", "@", "I4", {"A"})
        self._serial = r.text or ""

    def _on_close(self) -> None:
        self.link.close()

    def _reading(self) -> ScaleReading:
        r = self._ask("reading", self.command, "S", {"S", "D"}, slow=self.command == "S", retry=True)
        assert r.grams is not None
        return ScaleReading(r.grams, r.status == "S", time.monotonic())

    def _tare(self) -> None:
        self._ask("tare", "T", "T", {"S"}, slow=True)

    def _zero(self) -> None:
        self._ask("zero", "Z", "Z", {"A"}, slow=True)
