"""The EPick vacuum driver against its emulator: register layout, seal, porous, faults."""
from __future__ import annotations

import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal import registry
from hal.backends.epick import EPickSuctionCup, action_registers, decode_status
from hal.backends.modbus_rtu import with_crc
from hal.errors import DeviceDisconnected, DeviceFault, DeviceTimeout, ProtocolError
from hal.interfaces import LifecycleState
from hal.registry import BackendContext
from hal.safety import SafetyEnvelope
from sim.devices.epick_emulator import EPickEmulator, FixedSurface

H = bytes.fromhex


@pytest.fixture
def surface():
    return FixedSurface(seals=True, vacuum_kpa=55.0)


@pytest.fixture
def emulator(surface):
    em = EPickEmulator(surface).start()
    yield em
    em.stop()


@pytest.fixture
def cup(emulator):
    c = EPickSuctionCup("suction", emulator.url, timeout=1.0, seal_timeout=1.0)
    c.configure()
    c.activate()
    yield c
    c.close()


def test_register_layout_bytes():
    # rACT | rGTO, automatic mode; rPR 40 (60 kPa vacuum); rSP 10 (1 s); rFR 90 (10 kPa)
    assert action_registers(True, True, 0, 40, 10, 90) == [0x0900, 0x0028, 0x0A5A]
    assert action_registers(True, False, 1, 100, 0, 0) == [0x0300, 0x0064, 0x0000]  # advanced mode, release
    s = decode_status(H("F9 01 00 28 2D 00"))  # gOBJ 3, gSTA 3, gGTO 1, gACT 1; gripping; 45 kPa abs
    assert (s.gACT, s.gMOD, s.gGTO, s.gSTA, s.gOBJ, s.gVAS, s.gPR, s.gPO) == (1, 0, 1, 3, 3, 1, 0x28, 0x2D)
    assert s.vacuum_kpa == 55.0 and not s.object_detected
    s = decode_status(H("B9 01 00 28 2D 00"))
    assert s.gOBJ == 2 and s.object_detected
    s = decode_status(H("79 01 03 28 62 00"))
    assert s.gFLT == 3 and s.gOBJ == 1


def test_suction_on_writes_the_grip_request_and_reports_the_seal(emulator, cup):
    n = len(emulator.requests)
    r = cup.on()
    writes = [q for q in emulator.requests[n:] if q[1] == 0x10]
    assert writes == [with_crc(H("09 10 03 E8 00 03 06 09 00 00 28 0A 5A"))]
    assert r.on and r.sealed and r.vacuum_kpa == pytest.approx(55.0)
    assert cup.reading().sealed


def test_release_blows_off_then_stops(emulator, surface, cup):
    cup.on()
    n = len(emulator.requests)
    r = cup.release()
    writes = [q[7:13] for q in emulator.requests[n:] if q[1] == 0x10]
    assert writes == [H("09 00 00 FF 0A 5A"), H("01 00 00 64 0A 5A")]  # active release, then rGTO = 0
    assert not r.on and not r.sealed and r.vacuum_kpa == 0.0
    assert not surface.state().on


def test_off_is_a_passive_release(emulator, cup):
    cup.on()
    r = cup.off()
    assert not r.on and not r.sealed


def test_porous_material_is_no_seal_not_a_device_fault(emulator, surface, cup):
    surface.seals, surface.leak_kpa = False, 8.0  # air flows through the part: a partial vacuum
    r = cup.on()
    assert r.on and not r.sealed and 7.0 <= r.vacuum_kpa <= 9.0
    assert cup.last_fault == "porous material detected"
    assert cup.state is LifecycleState.ACTIVE


def test_nothing_under_the_cup_is_no_seal(emulator, surface, cup):
    surface.seals = False
    r = cup.on()
    assert not r.sealed and cup.last_fault == ""


def test_a_controller_fault_is_a_device_fault(emulator, cup):
    emulator.fault = 0x0C
    with pytest.raises(DeviceFault, match="suction: reading: gFLT 0x0c: internal fault"):
        cup.reading()
    assert cup.state is LifecycleState.FAULT
    cup.recover()
    assert cup.state is LifecycleState.ACTIVE


def test_from_config(emulator):
    cls = registry.lookup("suction", "epick")
    c = cls.from_config("cup", {"port": emulator.url, "max_vacuum_kpa": 70, "mode": "advanced"},
                        BackendContext(locations={}, safety=SafetyEnvelope()))
    assert c.pressure_request == 30 and c.mode == 1


@pytest.mark.parametrize("fault, error", [("garbage", ProtocolError), ("bad_crc", ProtocolError),
                                          ("silence", DeviceTimeout)])
def test_link_faults(emulator, cup, fault, error):
    cup.link.timeout = 0.3
    emulator.faults.inject(fault)
    t0 = time.monotonic()
    with pytest.raises(error, match="suction: reading"):
        cup.reading()
    assert time.monotonic() - t0 < 1.0
    if error is ProtocolError:
        assert cup.reading().on is False  # resynchronised
    else:
        assert cup.state is LifecycleState.FAULT


def test_disconnect_while_switching_on(emulator, cup):
    emulator.faults.inject("disconnect")
    with pytest.raises(DeviceDisconnected, match="suction: on"):
        cup.on()
    assert cup.state is LifecycleState.FAULT
    cup.recover()
    assert cup.on().sealed


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=16))
def test_status_decoder_takes_any_bytes(data):
    try:
        decode_status(data)
    except ProtocolError:
        pass
