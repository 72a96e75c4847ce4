"""A Mettler Toledo balance speaking MT-SICS on a serial line, over pyserial's socket://.

Commands (MT-SICS reference manual): S (stable weight, waits up to `stable_timeout`),
SI (immediate), Z / ZI (zero), T / TI (tare), TAC (clear tare), TA (query tare),
@ (reset: tare cleared, answers 'I4 A "<serial>"'), I4 (serial number). Weights as
"S S" / "S D", the value right-aligned in 10 characters, then the unit (g). Over
`capacity_g` the answer is "S +", below -`underload_g` "S -".

As strict as the balance (the reference manual's "Command formats": upper case, each
command closed by CR LF): a command is executed only once CR LF closes it, and only in
exactly the form the manual defines. Anything else, an unknown name, a parameter a
command does not take ("S I", "SI 1"), lower case, a stray space, a CR or LF inside the
line, is a syntax error: "ES". A lone LF does not close a command: it stays part of the
line, which the CR LF that eventually comes then closes as one malformed command, "ES"
(so "S<LF>" alone gets no answer at all). A byte that is not 7-bit ASCII stands for a
character garbled on the line (parity, baud rate): "ET".

Faults beyond the link's (`faults.inject(...)`, see `sim.devices.modbus_server.Faults`):
"busy" (next weight/zero/tare answer "<id> I"), "error" (next answer "EL"),
"overload" / "underload" (next weight answer "S +" / "S -"); "bad_crc" garbles a digit.

Start: ``MTSICSEmulator(model).start()`` then open ``emulator.url``.
"""
from __future__ import annotations

import time
from typing import Protocol

from sim.devices.modbus_server import SerialLinkServer

CRLF = b"\r\n"
MAX_LINE = 1024
# The commands this balance implements, each in the one form it accepts (no parameters).
COMMANDS = frozenset({"S", "SI", "Z", "ZI", "T", "TI", "TA", "TAC", "@", "I4"})


def command_of(request: bytes) -> str | None:
    """The command of a request line, if it is one in the manual's form; None: a syntax error.

    Raises UnicodeDecodeError for a byte that is not 7-bit ASCII (a transmission error)."""
    text = request.removesuffix(CRLF).decode("ascii")
    return text if text in COMMANDS else None


class ScaleModel(Protocol):
    def gross_grams(self) -> tuple[float, bool]:
        """What lies on the load cell, grams, and whether it is still."""
        ...


class FixedLoad:
    """A scale model without a world: a settable load."""

    def __init__(self, grams: float = 0.0, stable: bool = True) -> None:
        self.grams, self.stable = float(grams), stable

    def gross_grams(self) -> tuple[float, bool]:
        return self.grams, self.stable


class MTSICSEmulator(SerialLinkServer):
    def __init__(self, model: ScaleModel | None = None, *, serial: str = "B021002593", capacity_g: float = 32100.0,
                 underload_g: float = 100.0, decimals: int = 2, stable_timeout: float = 0.5,
                 host: str = "127.0.0.1", port: int = 0) -> None:
        super().__init__(host, port)
        self.model: ScaleModel = model if model is not None else FixedLoad()
        self.serial = serial
        self.capacity_g = float(capacity_g)
        self.underload_g = float(underload_g)
        self.decimals = int(decimals)
        self.stable_timeout = float(stable_timeout)
        self.zero_g = 0.0
        self.tare_g = 0.0

    # -- framing ----------------------------------------------------------------------
    def take_request(self, buf: bytearray) -> bytes | None:
        """One line closed by CR LF, the only terminator the balance knows; a lone LF or CR
        is kept as a character of the line (and makes it a syntax error)."""
        i = buf.find(CRLF)
        if i < 0:
            if len(buf) > MAX_LINE:
                buf.clear()  # the balance's input buffer overflows: what it held is lost
            return None
        line = bytes(buf[: i + 2])
        del buf[: i + 2]
        return line

    def corrupt(self, response: bytes) -> bytes:
        out = bytearray(response)
        for i, c in enumerate(out):
            if chr(c).isdigit():
                out[i] = ord("?")
                break
        else:
            out[:1] = b"\xfe"
        return bytes(out)

    # -- commands ---------------------------------------------------------------------
    def _line(self, text: str) -> bytes:
        return text.encode("ascii") + b"\r\n"

    def _weight(self, flag: str, grams: float) -> str:
        return f"{flag} {grams:>10.{self.decimals}f} g"

    def _wait_stable(self) -> tuple[float, bool]:
        deadline = time.monotonic() + self.stable_timeout
        grams, stable = self.model.gross_grams()
        while not stable and time.monotonic() < deadline:
            time.sleep(0.02)
            grams, stable = self.model.gross_grams()
        return grams, stable

    def respond(self, request: bytes) -> bytes | None:
        try:
            name = command_of(request)
        except UnicodeDecodeError:
            return self._line("ET")
        if name is None:
            return self._line("ES")
        f = self.faults
        if f.take("error"):
            return self._line("EL")
        if name in ("S", "SI"):
            if f.take("busy"):
                return self._line("S I")
            if f.take("overload"):
                return self._line("S +")
            if f.take("underload"):
                return self._line("S -")
            gross, stable = self._wait_stable() if name == "S" else self.model.gross_grams()
            if name == "S" and not stable:
                return self._line("S I")
            above_zero = gross - self.zero_g
            if above_zero > self.capacity_g:
                return self._line("S +")
            if above_zero < -self.underload_g:
                return self._line("S -")
            net = above_zero - self.tare_g
            return self._line("S " + self._weight("S" if stable else "D", net))
        if name in ("Z", "ZI"):
            if f.take("busy"):
                return self._line("Z I")
            gross, stable = self._wait_stable() if name == "Z" else self.model.gross_grams()
            if name == "Z" and not stable:
                return self._line("Z I")
            self.zero_g, self.tare_g = gross, 0.0
            return self._line("Z A" if name == "Z" else "ZI " + ("S" if stable else "D"))
        if name in ("T", "TI"):
            if f.take("busy"):
                return self._line(f"{name} I")
            gross, stable = self._wait_stable() if name == "T" else self.model.gross_grams()
            if name == "T" and not stable:
                return self._line("T I")
            tare = gross - self.zero_g
            if tare > self.capacity_g:
                return self._line(f"{name} +")
            if tare < -self.underload_g:
                return self._line(f"{name} -")
            self.tare_g = tare
            return self._line(name + " " + self._weight("S" if stable or name == "T" else "D", tare))
        if name == "TA":
            return self._line("TA A " + f"{self.tare_g:>10.{self.decimals}f} g")
        if name == "TAC":
            self.tare_g = 0.0
            return self._line("TAC A")
        if name in ("@", "I4"):
            if name == "@":
                self.tare_g = 0.0
            return self._line(f'I4 A "{self.serial}"')
        return self._line("ES")
