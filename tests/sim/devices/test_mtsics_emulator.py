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
