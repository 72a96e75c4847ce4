"""The MT-SICS emulator on a raw socket: commands and answers as the reference manual writes them."""
from __future__ import annotations

import socket

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.devices.mtsics_emulator import FixedLoad, MTSICSEmulator


@pytest.fixture
def balance():
    load = FixedLoad(100.0)
    em = MTSICSEmulator(load, stable_timeout=0.05).start()
    host, port = em.url.removeprefix("socket://").split(":")
    sock = socket.create_connection((host, int(port)), timeout=1.0)
    f = sock.makefile("rwb", buffering=0)

    def ask(cmd: bytes) -> bytes:
        f.write(cmd)
        return f.readline()

    yield em, load, ask
    sock.close()
    em.stop()


def test_weights_in_the_manuals_format(balance):
    em, load, ask = balance
    assert ask(b"S\r\n") == b"S S     100.00 g\r\n"  # value right-aligned in 10 characters
    load.stable = False
    assert ask(b"SI\r\n") == b"S D     100.00 g\r\n"
    assert ask(b"S\r\n") == b"S I\r\n"  # no stability within the timeout
    load.grams, load.stable = 40000.0, True
    assert ask(b"S\r\n") == b"S +\r\n"
    load.grams = -500.0
    assert ask(b"SI\r\n") == b"S -\r\n"


def test_zero_tare_reset_and_errors(balance):
    em, load, ask = balance
    assert ask(b"T\r\n") == b"T S     100.00 g\r\n"
    assert ask(b"SI\r\n") == b"S S       0.00 g\r\n"
    assert ask(b"TAC\r\n") == b"TAC A\r\n"
    assert ask(b"Z\r\n") == b"Z A\r\n"
    load.grams = 112.5
    assert ask(b"SI\r\n") == b"S S      12.50 g\r\n"
    assert ask(b"@\r\n") == b'I4 A "B021002593"\r\n'
    assert ask(b"XYZ\r\n") == b"ES\r\n"
    assert ask(b"\xff\r\n") == b"ET\r\n"
    em.faults.inject("busy")
    assert ask(b"Z\r\n") == b"Z I\r\n"
    em.faults.inject("error")
    assert ask(b"S\r\n") == b"EL\r\n"


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=40))
def test_the_emulator_takes_any_bytes(data):
    em = MTSICSEmulator(FixedLoad(1.0), stable_timeout=0.0)
    buf = bytearray(data + b"\r\n")
    while (req := em.take_request(buf)) is not None:
        out = em.respond(req)
        assert out is None or out.endswith(b"\r\n")


# -- as strict as the balance (issue #15) ---------------------------------------------------------


@pytest.mark.parametrize("command", [b"S I\r\n", b"SI 1\r\n", b"S S\r\n", b"Z A\r\n", b"si\r\n", b" S\r\n",
                                     b"S \r\n", b"TA X\r\n", b"\r\n", b"S\rSI\r\n"])
def test_anything_but_a_command_in_the_manuals_form_is_a_syntax_error(balance, command):
    em, load, ask = balance
    assert ask(command) == b"ES\r\n"
    assert ask(b"SI\r\n") == b"S S     100.00 g\r\n"  # and the balance goes on as before


def test_a_command_closed_by_lf_alone_is_not_executed(balance):
    em, load, ask = balance
    host, port = em.url.removeprefix("socket://").split(":")
    with socket.create_connection((host, int(port)), timeout=0.3) as raw:
        raw.sendall(b"T\n")  # LF only: the command is not closed, so no tare and no answer
        with pytest.raises(TimeoutError):
            raw.recv(64)
        assert em.tare_g == 0.0
        raw.sendall(b"SI\r\n")  # the CR LF closes "T<LF>SI": not a command
        assert read_line(raw) == b"ES\r\n"
        raw.sendall(b"SI\r\n")
        assert read_line(raw) == b"S S     100.00 g\r\n"  # untared: the T was never executed


def read_line(sock: socket.socket) -> bytes:
    out = b""
    while not out.endswith(b"\r\n"):
        chunk = sock.recv(64)
        if not chunk:
            break
        out += chunk
    return out


def test_a_bare_cr_does_not_close_a_command_either(balance):
    em, load, ask = balance
    assert ask(b"Z\rS\r\n") == b"ES\r\n"
    assert em.zero_g == 0.0
