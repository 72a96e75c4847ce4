"""Held-out check: an independent MT-SICS client on a raw socket against the balance emulator.

No third-party MT-SICS library is worth pinning, so this client is written from the
reference manual's command and response formats alone (socket + re, nothing of ours but
the emulator): each command closed by CR LF, each answer one CR LF line. It checks SI,
S, T, Z, a syntax error for anything that is not a command, and that a command closed
by LF alone is not executed.
"""
from __future__ import annotations

import re
import socket

import pytest

from sim.devices.mtsics_emulator import FixedLoad, MTSICSEmulator

# "<id> <S|D> <value right-aligned in 10> <unit>", "<id> <A|I|+|->", the general errors
WEIGHT = re.compile(rb"^(S|T) ([SD]) ([ -]{0,9}-?\d+(?:\.\d+)?) (g|kg|mg)\r\n$")
STATUS = re.compile(rb"^([A-Z][A-Z0-9]*) ([AI+\-])\r\n$")


class SicsClient:
    def __init__(self, url: str) -> None:
        host, port = url.removeprefix("socket://").split(":")
        self.sock = socket.create_connection((host, int(port)), timeout=1.0)
        self.pending = b""

    def ask(self, command: bytes, terminator: bytes = b"\r\n") -> bytes:
        self.sock.sendall(command + terminator)
        return self.line()

    def line(self) -> bytes:
        while b"\r\n" not in self.pending:
            chunk = self.sock.recv(256)
            if not chunk:
                raise ConnectionError("balance closed the line")
            self.pending += chunk
        line, self.pending = self.pending.split(b"\r\n", 1)
        return line + b"\r\n"

    def weight(self, command: bytes) -> tuple[bytes, float]:
        answer = self.ask(command)
        m = WEIGHT.match(answer)
        assert m, f"{command!r} answered {answer!r}, not a weight line"
        assert len(m[3]) == 10, f"value field of {answer!r} is not 10 characters"
        return m[2], float(m[3])


@pytest.fixture
def balance():
    load = FixedLoad(250.0)
    em = MTSICSEmulator(load, stable_timeout=0.1).start()
    client = SicsClient(em.url)
    yield client, load
    client.sock.close()
    em.stop()


def test_weigh_tare_zero_as_the_manual_writes_them(balance):
    c, load = balance
    assert c.weight(b"SI") == (b"S", 250.0)
    assert c.weight(b"S") == (b"S", 250.0)
    assert WEIGHT.match(c.ask(b"T"))  # "T S <tare> g"
    assert c.weight(b"SI") == (b"S", 0.0)
    load.grams = 260.0
    assert c.weight(b"S") == (b"S", 10.0)
    assert STATUS.match(c.ask(b"Z"))[2] == b"A"
    assert c.weight(b"SI") == (b"S", 0.0)
    load.stable = False
    assert c.weight(b"SI")[0] == b"D"
    assert STATUS.match(c.ask(b"S")).groups() == (b"S", b"I")  # no stability in time


@pytest.mark.parametrize("command", [b"XYZ", b"S I", b"s", b"SI 2"])
def test_not_a_command_is_a_syntax_error(balance, command):
    c, load = balance
    assert c.ask(command) == b"ES\r\n"


def test_lf_alone_does_not_close_a_command(balance):
    c, load = balance
    c.sock.sendall(b"SI\n")
    c.sock.settimeout(0.3)
    with pytest.raises(TimeoutError):
        c.line()
    c.sock.settimeout(1.0)
    assert c.ask(b"") == b"ES\r\n"  # CR LF now closes "SI<LF>": malformed
    assert c.weight(b"SI") == (b"S", 250.0)
