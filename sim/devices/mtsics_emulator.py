"""A Mettler Toledo balance speaking MT-SICS on a serial line, over pyserial's socket://.

Commands (MT-SICS reference manual): S (stable weight, waits up to `stable_timeout`),
SI (immediate), Z / ZI (zero), T / TI (tare), TAC (clear tare), TA (query tare),
@ (reset: tare cleared, answers 'I4 A "<serial>"'), I4 (serial number). Unknown
commands get "ES". Weights as "S S" / "S D", the value right-aligned in 10 characters,
then the unit (g). Over `capacity_g` the answer is "S +", below -`underload_g` "S -".

Faults beyond the link's (`faults.inject(...)`, see `sim.devices.modbus_server.Faults`):
"busy" (next weight/zero/tare answer "<id> I"), "error" (next answer "EL"),
"overload" / "underload" (next weight answer "S +" / "S -"); "bad_crc" garbles a digit.

Start: ``MTSICSEmulator(model).start()`` then open ``emulator.url``.
"""
from __future__ import annotations

import time
from typing import Protocol

from sim.devices.modbus_server import SerialLinkServer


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
        i = buf.find(b"\n")
        if i < 0:
            if len(buf) > 1024:
                buf.clear()
            return None
        line = bytes(buf[: i + 1])
        del buf[: i + 1]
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
            cmd = request.decode("ascii").strip("\r\n")
        except UnicodeDecodeError:
            return self._line("ET")
        f = self.faults
        if f.take("error"):
            return self._line("EL")
        name = cmd.split(" ")[0] if cmd else ""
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
        if name == "TA" and cmd == "TA":
            return self._line("TA A " + f"{self.tare_g:>10.{self.decimals}f} g")
        if name == "TAC":
            self.tare_g = 0.0
            return self._line("TAC A")
        if name in ("@", "I4"):
            if name == "@":
                self.tare_g = 0.0
            return self._line(f'I4 A "{self.serial}"')
        return self._line("ES")
