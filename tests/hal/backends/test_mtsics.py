"""MT-SICS: the response lines of the reference manual, the driver against the emulator, faults."""
from __future__ import annotations

import re
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal import registry
from hal.backends.mtsics import MTSICSScale, expect, parse_line
from hal.errors import DeviceDisconnected, DeviceFault, DeviceTimeout, ProtocolError
from hal.interfaces import LifecycleState
from hal.registry import BackendContext
from hal.safety import SafetyEnvelope
from sim.devices.mtsics_emulator import FixedLoad, MTSICSEmulator
from scripted_port import ScriptedPort


# -- lines of the reference manual -----------------------------------------------------------


@pytest.mark.parametrize("line, id_, status, grams", [
    (b"S S      100.00 g\r\n", "S", "S", 100.0),  # "S" example: stable 100.00 g
    (b"S S     100.00 g\r\n", "S", "S", 100.0),  # the 10-character value field
    (b"S D      129.07 g\r\n", "S", "D", 129.07),  # "SI" example: dynamic
    (b"S S    -0.25 g\r\n", "S", "S", -0.25),
    (b"S S     1.2345 kg\r\n", "S", "S", 1234.5),
    (b"S D       12 mg\r\n", "S", "D", 0.012),
    (b"T S     100.00 g\r\n", "T", "S", 100.0),  # "T" example: tare stored
])
def test_weight_lines(line, id_, status, grams):
    r = parse_line(line)
    assert (r.id, r.status) == (id_, status) and r.grams == pytest.approx(grams)


@pytest.mark.parametrize("line, id_, status", [
    (b"S I\r\n", "S", "I"), (b"S +\r\n", "S", "+"), (b"S -\r\n", "S", "-"),
    (b"Z A\r\n", "Z", "A"), (b"Z I\r\n", "Z", "I"), (b"Z +\r\n", "Z", "+"), (b"T I\r\n", "T", "I"),
])
def test_status_lines(line, id_, status):
    r = parse_line(line)
    assert (r.id, r.status, r.grams) == (id_, status, None)


def test_serial_number_line():
    r = parse_line(b'I4 A "B021002593"\r\n')
    assert (r.id, r.status, r.text) == ("I4", "A", "B021002593")


@pytest.mark.parametrize("line, meaning", [(b"ES\r\n", "syntax error"), (b"ET\r\n", "transmission error"),
                                           (b"EL\r\n", "logical error")])
def test_general_errors_are_protocol_errors(line, meaning):
    with pytest.raises(ProtocolError, match=f"scale: reading: balance answered E.: {meaning}"):
        parse_line(line, "scale", "reading")


@pytest.mark.parametrize("line, match", [(b"S S 100.00 stone\r\n", "unknown unit"), (b"S S abc g\r\n", "not an MT"),
                                         (b"\xff\xfe\r\n", "not ASCII"), (b"S S\x00 1 g\r\n", "control"),
                                         (b"", "not an MT")])
def test_garbage_lines(line, match):
    with pytest.raises(ProtocolError, match=match):
        parse_line(line)


@pytest.mark.parametrize("line, error", [(b"S I", "not executable"), (b"S +", "overload"), (b"S -", "underload")])
def test_refusals_are_device_faults_naming_the_command(line, error):
    with pytest.raises(DeviceFault, match=re.escape(f"balance answered '{line.decode()}'") + f".*{error}"):
        expect(parse_line(line), "S", {"S", "D"}, "scale", "reading")


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=64))
def test_arbitrary_bytes_only_ever_raise_protocol_error(data):
    try:
        parse_line(data)
    except ProtocolError:
        pass


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet="SDIAZT+-. 0123456789gk\"", max_size=30))
def test_arbitrary_sics_like_text_only_ever_raises_protocol_error(text):
    try:
        parse_line(text.encode() + b"\r\n")
    except ProtocolError:
        pass


# -- driver against the emulator -----------------------------------------------------------


@pytest.fixture
def load():
    return FixedLoad(1234.56)


@pytest.fixture
def emulator(load):
    em = MTSICSEmulator(load, stable_timeout=0.1).start()
    yield em
    em.stop()


@pytest.fixture
def scale(emulator):
    s = MTSICSScale("scale", emulator.url, timeout=1.0, stable_timeout=0.3)
    s.configure()
    s.activate()
    yield s
    s.close()


def test_configure_resets_and_reads_the_serial_number(emulator, scale):
    assert emulator.requests[0] == b"@\r\n"
    assert scale.serial == "B021002593"


def test_reading_tare_zero_bytes_and_values(emulator, load, scale):
    r = scale.reading()
    assert emulator.requests[-1] == b"SI\r\n"
    assert r.grams == pytest.approx(1234.56) and r.stable
    scale.tare()
    assert emulator.requests[-1] == b"T\r\n"
    load.grams = 1300.0
    assert scale.reading().grams == pytest.approx(65.44)
    scale.zero()
    assert emulator.requests[-1] == b"Z\r\n"
    assert scale.reading().grams == pytest.approx(0.0)
    load.stable = False
    assert not scale.reading().stable


def test_stable_command_waits_then_refuses(emulator, load):
    s = MTSICSScale("scale", emulator.url, command="S", timeout=1.0, stable_timeout=0.3)
    s.configure()
    s.activate()
    assert s.reading().stable
    load.stable = False
    with pytest.raises(DeviceFault, match="scale: reading: balance answered 'S I'"):
        s.reading()
    s.close()


def test_overload_and_busy_are_device_faults(emulator, load, scale):
    load.grams = 40000.0
    with pytest.raises(DeviceFault, match="overload"):
        scale.reading()
    assert scale.state is LifecycleState.FAULT
    load.grams = 10.0
    scale.recover()
    emulator.faults.inject("busy")
    with pytest.raises(DeviceFault, match="'T I'"):
        scale.tare()


def test_logical_error_is_a_protocol_error(emulator, scale):
    emulator.faults.inject("error")
    with pytest.raises(ProtocolError, match="scale: zero: balance answered EL"):
        scale.zero()
    assert scale.reading().grams == pytest.approx(1234.56)


def test_from_config(emulator):
    s = registry.lookup("scale", "mtsics").from_config(
        "tote_scale", {"port": emulator.url, "command": "S"}, BackendContext(locations={}, safety=SafetyEnvelope()))
    assert isinstance(s, MTSICSScale) and s.command == "S"


def test_delay_times_out_within_the_timeout(emulator, scale):
    scale.link.timeout = 0.3
    emulator.faults.delay_s = 1.5
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match="scale: reading: no answer to 'SI'"):
        scale.reading()
    assert time.monotonic() - t0 < 1.0
    assert scale.state is LifecycleState.FAULT


@pytest.mark.parametrize("fault", ["garbage", "bad_crc"])
def test_garbled_answers_are_protocol_errors_then_resync(emulator, scale, fault):
    emulator.faults.garbage = b"\x00\x13"
    emulator.faults.inject(fault)
    with pytest.raises(ProtocolError, match="scale: reading"):
        scale.reading()
    assert scale.reading().grams == pytest.approx(1234.56)


def test_disconnect_mid_tare_is_disconnected_and_fault(emulator, scale):
    emulator.faults.inject("disconnect")
    with pytest.raises(DeviceDisconnected, match="scale: tare"):
        scale.tare()
    assert scale.state is LifecycleState.FAULT
    scale.recover()
    assert scale.reading().stable


def test_disconnect_during_a_reading_reconnects(emulator, scale):
    emulator.faults.inject("disconnect")
    assert scale.reading().grams == pytest.approx(1234.56)
    assert scale.state is LifecycleState.ACTIVE


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_the_line_reader_on_arbitrary_bytes_raises_only_protocol_error_or_timeout(reply):
    import hal.backends.mtsics as mod

    link = mod.SerialLineLink("scale", "scripted://", 9600, 0.01)
    link._port = ScriptedPort(reply)
    try:
        link.command("reading", "SI")
    except (ProtocolError, DeviceTimeout):
        pass
