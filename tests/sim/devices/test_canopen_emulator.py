"""The CANopen load-cell emulator on python-can's virtual bus, frame by frame."""
from __future__ import annotations

import struct
import time
import uuid

import can
import pytest

from sim.devices.canopen_scale_emulator import CANopenScaleEmulator
from sim.devices.mtsics_emulator import FixedLoad

H = bytes.fromhex


@pytest.fixture
def node():
    channel = f"pf-{uuid.uuid4().hex[:8]}"
    bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    load = FixedLoad(250.0)
    em = CANopenScaleEmulator(load, channel=channel, node_id=7, period=0.01, heartbeat=0.05).start()
    yield em, load, bus
    em.stop()
    bus.shutdown()


def frames(bus, seconds):
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        m = bus.recv(timeout=0.01)
        if m is not None:
            out.append((m.arbitration_id, bytes(m.data)))
    return out


def send(bus, arbitration_id, data):
    bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))


def test_boot_up_pre_operational_then_operational(node):
    em, load, bus = node
    seen = frames(bus, 0.15)
    assert (0x707, H("00")) in seen or (0x707, H("7F")) in seen  # boot-up / heartbeat pre-operational
    assert not [d for i, d in seen if i == 0x187]  # no PDOs before NMT start
    send(bus, 0x000, H("01 07"))
    seen = frames(bus, 0.15)
    tpdos = [d for i, d in seen if i == 0x187]
    assert len(tpdos) >= 3 and tpdos[-1] == struct.pack("<fBB", 250.0, 0x01, 0)
    assert (0x707, H("05")) in seen  # heartbeat: operational
    send(bus, 0x000, H("02 00"))  # stop all nodes
    frames(bus, 0.1)  # drain what was sent before the stop
    assert not [d for i, d in frames(bus, 0.1) if i == 0x187]


def test_tare_zero_and_acknowledgement(node):
    em, load, bus = node
    send(bus, 0x000, H("01 07"))
    time.sleep(0.1)
    send(bus, 0x207, H("01 2A"))  # tare, sequence 42
    time.sleep(0.1)
    last = [d for i, d in frames(bus, 0.1) if i == 0x187][-1]
    assert last == struct.pack("<fBB", 0.0, 0x09, 42)  # stable | net, ack 42
    load.grams = 300.0
    send(bus, 0x207, H("02 2B"))  # zero
    time.sleep(0.1)
    last = [d for i, d in frames(bus, 0.1) if i == 0x187][-1]
    assert last == struct.pack("<fBB", 0.0, 0x01, 43)
    send(bus, 0x207, H("09 2C"))  # unknown command: not acknowledged
    time.sleep(0.1)
    assert [d for i, d in frames(bus, 0.1) if i == 0x187][-1][5] == 43


def test_stale_and_garbage_injection(node):
    em, load, bus = node
    send(bus, 0x000, H("01 07"))
    time.sleep(0.1)
    em.faults.inject("stale", 1000)
    frames(bus, 0.1)  # drain what was sent before
    assert not [d for i, d in frames(bus, 0.1) if i == 0x187]
    em.faults.clear()
    em.faults.inject("garbage", 1)
    assert H("DE AD 00") in [d for i, d in frames(bus, 0.1) if i == 0x187]
