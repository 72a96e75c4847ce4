"""The CANopen load cell on python-can's virtual bus: PDO bytes, tare / zero, stale PDOs."""
from __future__ import annotations

import struct
import time
import uuid

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal import registry
from hal.backends.canopen_scale import CANopenScale, WeightPdo, command_pdo, parse_tpdo
from hal.errors import DeviceFault, DeviceTimeout, ProtocolError
from hal.interfaces import LifecycleState
from hal.registry import BackendContext
from hal.safety import SafetyEnvelope
from sim.devices.canopen_scale_emulator import CANopenScaleEmulator
from sim.devices.mtsics_emulator import FixedLoad

H = bytes.fromhex


def test_tpdo_payload_bytes():
    # 100.0 g = 0x42C80000 as float32, little endian; status stable | net; ack 7
    assert parse_tpdo(H("00 00 C8 42 09 07")) == WeightPdo(100.0, 0x09, 7)
    pdo = parse_tpdo(H("00 00 C8 C2 04 00"))
    assert pdo.grams == -100.0 and not pdo.stable and pdo.status == 0x04
    assert command_pdo(0x01, 5) == H("01 05") and command_pdo(0x02, 6) == H("02 06")


@pytest.mark.parametrize("data, match", [(H("00 00 C8"), "3 bytes"), (H("00 00 C0 7F 01 00"), "finite"),
                                         (H("00 00 80 7F 01 00"), "finite"), (b"", "0 bytes")])
def test_malformed_tpdos_are_protocol_errors(data, match):
    with pytest.raises(ProtocolError, match=match):
        parse_tpdo(data, "scale", "reading")


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=8))
def test_arbitrary_payloads_only_ever_raise_protocol_error(data):
    try:
        parse_tpdo(data)
    except ProtocolError:
        pass


@pytest.fixture
def channel():
    return f"pf-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def load():
    return FixedLoad(500.0)


@pytest.fixture
def emulator(channel, load):
    em = CANopenScaleEmulator(load, channel=channel, node_id=5, period=0.01).start()
    yield em
    em.stop()


@pytest.fixture
def sniffer(channel):
    bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    yield bus
    bus.shutdown()


@pytest.fixture
def scale(emulator, channel):
    s = CANopenScale("scale", channel, interface="virtual", node_id=5, period=0.01, stale_periods=20, timeout=1.0)
    s.configure()
    s.activate()
    yield s
    s.close()


def wait_frame(scale, pred, timeout=2.0):
    """Wait until the driver's newest TPDO (a WeightPdo or a ProtocolError) satisfies `pred`."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        latest = scale.latest()
        if latest is not None and pred(latest[1]):
            return
        time.sleep(0.005)
    raise AssertionError("no such TPDO in time")


def pdo(pred):
    return lambda v: isinstance(v, WeightPdo) and pred(v)


def frames(bus, seconds=0.1):
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        m = bus.recv(timeout=0.01)
        if m is not None:
            out.append((m.arbitration_id, bytes(m.data)))
    return out


def test_configure_starts_the_node_and_reads_a_weight(emulator, sniffer, channel):
    s = CANopenScale("scale", channel, interface="virtual", node_id=5, period=0.01)
    s.configure()
    s.activate()
    seen = frames(sniffer, 0.1)
    assert (0x000, H("01 05")) in seen  # NMT start node 5
    tpdos = [d for i, d in seen if i == 0x185]
    assert tpdos and tpdos[-1] == struct.pack("<fBB", 500.0, 0x01, 0)
    r = s.reading()
    assert r.grams == pytest.approx(500.0) and r.stable
    s.close()


def test_tare_and_zero_send_rpdo1_and_wait_for_the_acknowledgement(emulator, load, sniffer, scale):
    scale.tare()
    seen = frames(sniffer, 0.05)
    rpdo = [d for i, d in seen if i == 0x205]
    assert len(rpdo) == 1 and rpdo[0][0] == 0x01
    assert any(i == 0x185 and d[5] == rpdo[0][1] and d[4] & 0x08 for i, d in seen)  # ack, net bit
    load.grams = 650.0
    wait_frame(scale, pdo(lambda v: abs(v.grams - 150.0) < 1e-3))
    assert scale.reading().grams == pytest.approx(150.0)
    scale.zero()
    assert scale.reading().grams == pytest.approx(0.0)  # zero waited for its acknowledgement


def test_a_stale_reading_is_a_device_fault(emulator, scale):
    assert scale.reading().grams == pytest.approx(500.0)
    emulator.faults.inject("stale", 100000)
    time.sleep(0.4)
    with pytest.raises(DeviceFault, match=r"scale: reading: reading is .* old \(limit 0.200 s\)"):
        scale.reading()
    assert scale.state is LifecycleState.FAULT
    emulator.faults.clear()
    scale.recover()
    assert scale.reading().grams == pytest.approx(500.0)


def test_a_few_missed_tpdos_are_waited_for_not_a_fault(emulator, scale):
    # 40 periods missed (0.4 s): past the 0.2 s staleness limit, within the 1 s timeout
    assert scale.reading().grams == pytest.approx(500.0)
    emulator.faults.inject("stale", 40)
    time.sleep(0.3)
    started = time.monotonic()
    r = scale.reading()  # waits for the next TPDO instead of failing
    assert r.grams == pytest.approx(500.0) and time.monotonic() - r.timestamp < 0.2
    assert time.monotonic() - started < 1.0
    assert scale.state is LifecycleState.ACTIVE


def test_a_garbled_tpdo_is_a_protocol_error(emulator, scale):
    emulator.faults.inject("garbage", 1000)
    wait_frame(scale, lambda v: isinstance(v, ProtocolError))
    with pytest.raises(ProtocolError, match="scale: reading: TPDO1 has 3 bytes"):
        scale.reading()
    emulator.faults.clear()
    wait_frame(scale, pdo(lambda v: True))
    assert scale.reading().stable


@pytest.mark.parametrize("grams, match", [(40000.0, "over range"), (-500.0, "under range")])
def test_over_and_under_range_are_device_faults(emulator, load, scale, grams, match):
    load.grams = grams
    wait_frame(scale, pdo(lambda v: v.status & 0x06))
    with pytest.raises(DeviceFault, match=match):
        scale.reading()


def test_sensor_error_bit(emulator, scale):
    emulator.faults.inject("error", 1000)
    wait_frame(scale, pdo(lambda v: v.status & 0x80))
    with pytest.raises(DeviceFault, match="sensor error"):
        scale.reading()


def test_no_node_on_the_bus_times_out(channel):
    s = CANopenScale("scale", channel, interface="virtual", node_id=9, timeout=0.2)
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match=r"scale: configure: no TPDO1 \(0x189\) from node 9"):
        s.configure()
    assert time.monotonic() - t0 < 1.0
    assert s.state is LifecycleState.FAULT
    s.close()


def test_unacknowledged_command_times_out(emulator, scale):
    emulator.stop()
    with pytest.raises((DeviceTimeout, DeviceFault)):
        scale.tare()


def test_from_config(channel):
    s = registry.lookup("scale", "canopen").from_config(
        "bin_scale", {"interface": "virtual", "channel": channel, "node_id": 12, "period": 0.05},
        BackendContext(locations={}, safety=SafetyEnvelope()))
    assert isinstance(s, CANopenScale) and s.node_id == 12 and s.max_age == pytest.approx(0.25)


def test_a_rebooted_node_is_started_again_and_readings_resume_without_recover(emulator, sniffer, scale):
    assert scale.reading().grams == pytest.approx(500.0)
    frames(sniffer, 0.05)  # what was on the bus before
    rebooted = time.monotonic()
    emulator.reboot()
    seen = frames(sniffer, 0.3)  # longer than the 0.2 s after which a reading is stale
    boot = seen.index((0x705, H("00")))  # boot-up of node 5
    start = seen.index((0x000, H("01 05")), boot)  # the driver's NMT start, after it
    assert not [d for i, d in seen[boot:start] if i == 0x185]  # pre-operational until started
    assert [d for i, d in seen[start:] if i == 0x185][-1] == struct.pack("<fBB", 500.0, 0x01, 0)
    r = scale.reading()  # fresh, not stale: no recover() needed
    assert r.grams == pytest.approx(500.0) and r.timestamp > rebooted + 0.2
    assert scale.state is LifecycleState.ACTIVE and scale.restarts == 1


def test_another_nodes_boot_up_or_a_heartbeat_is_not_a_reboot(emulator, sniffer, scale):
    frames(sniffer, 0.05)  # the NMT start of configure
    sniffer.send(can.Message(arbitration_id=0x706, data=H("00"), is_extended_id=False))  # node 6 boots
    sniffer.send(can.Message(arbitration_id=0x705, data=H("05"), is_extended_id=False))  # node 5 operational
    assert not [d for i, d in frames(sniffer, 0.1) if i == 0x000]
    assert scale.restarts == 0
