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


# -- as strict as the devices: reboot, SDO server (issue #15) ------------------------------------


def test_reboot_sends_boot_up_and_waits_pre_operational_until_started(node):
    em, load, bus = node
    send(bus, 0x000, H("01 07"))
    send(bus, 0x207, H("01 2A"))  # tare, sequence 42: lost in the reboot
    frames(bus, 0.1)  # the boot-up of the start and the PDOs so far
    em.reboot()
    seen = frames(bus, 0.15)
    boot = seen.index((0x707, H("00")))
    assert not [d for i, d in seen[boot:] if i == 0x187]  # pre-operational: no PDO
    assert (0x707, H("7F")) in seen[boot:]  # heartbeat: pre-operational
    send(bus, 0x000, H("01 07"))
    tpdos = [d for i, d in frames(bus, 0.1) if i == 0x187]
    assert tpdos and tpdos[-1] == struct.pack("<fBB", 250.0, 0x01, 0)  # gross again, ack cleared


def sdo(bus, request_hex, node_id=7, wait=0.2):
    """Send one SDO request to the node; its answers on 0x580 + node (hex), in order."""
    send(bus, 0x600 + node_id, H(request_hex))
    return [d.hex(" ").upper() for i, d in frames(bus, wait) if i == 0x580 + node_id]


@pytest.mark.parametrize("request_hex, answer_hex", [
    ("40 00 10 00 00 00 00 00", "43 00 10 00 94 01 00 00"),  # 0x1000 device type: CiA 404, UNSIGNED32
    ("40 01 10 00 00 00 00 00", "4F 01 10 00 00 00 00 00"),  # 0x1001 error register, UNSIGNED8
    ("40 17 10 00 00 00 00 00", "4B 17 10 00 32 00 00 00"),  # 0x1017 heartbeat 50 ms, UNSIGNED16
    ("40 18 10 00 00 00 00 00", "4F 18 10 00 04 00 00 00"),  # 0x1018 sub 0: 4 entries
    ("40 18 10 01 00 00 00 00", "43 18 10 01 78 56 34 12"),  # vendor id
    ("40 18 10 02 00 00 00 00", "43 18 10 02 04 04 00 00"),  # product code
    ("40 18 10 03 00 00 00 00", "43 18 10 03 02 00 01 00"),  # revision 1.2
    ("40 18 10 04 00 00 00 00", "43 18 10 04 EF BE AD DE"),  # serial number
    ("40 00 20 00 00 00 00 00", "80 00 20 00 00 00 02 06"),  # no object 0x2000: 0x06020000
    ("40 18 10 05 00 00 00 00", "80 18 10 05 11 00 09 06"),  # no sub-index 5: 0x06090011
    ("23 00 10 00 00 00 00 00", "80 00 10 00 02 00 01 06"),  # write to read-only 0x1000: 0x06010002
    ("23 18 10 01 00 00 00 00", "80 18 10 01 02 00 01 06"),  # vendor id is read-only too
    ("23 00 30 00 00 00 00 00", "80 00 30 00 00 00 02 06"),  # write to no object: 0x06020000 first
    ("23 17 10 00 64 00 00 00", "80 17 10 00 10 00 07 06"),  # 4 bytes into UNSIGNED16: 0x06070010
    ("60 00 10 00 00 00 00 00", "80 00 10 00 01 00 04 05"),  # upload segment, no transfer: 0x05040001
    ("A0 00 10 00 00 00 00 00", "80 00 10 00 01 00 04 05"),  # block upload: not served
])
def test_sdo_expedited_upload_and_aborts_byte_for_byte(request_hex, answer_hex):
    channel = f"pf-{uuid.uuid4().hex[:8]}"
    bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    em = CANopenScaleEmulator(FixedLoad(1.0), channel=channel, node_id=7, heartbeat=0.05, vendor_id=0x12345678,
                              product_code=0x0404, revision=0x00010002, serial_number=0xDEADBEEF).start()
    try:
        assert sdo(bus, request_hex) == [answer_hex]
    finally:
        em.stop()
        bus.shutdown()


def test_sdo_download_of_the_heartbeat_time(node):
    em, load, bus = node
    assert sdo(bus, "2B 17 10 00 C8 00 00 00") == ["60 17 10 00 00 00 00 00"]  # 200 ms, confirmed
    assert em.heartbeat == pytest.approx(0.2)
    assert sdo(bus, "40 17 10 00 00 00 00 00") == ["4B 17 10 00 C8 00 00 00"]
    assert sdo(bus, "2B 17 10 00 00 00 00 00") == ["60 17 10 00 00 00 00 00"]  # 0: heartbeat off
    frames(bus, 0.05)
    assert not [d for i, d in frames(bus, 0.2) if i == 0x707]


def test_sdo_requests_not_answered(node):
    em, load, bus = node
    assert sdo(bus, "80 00 10 00 00 00 04 05") == []  # the client's abort needs no answer
    assert sdo(bus, "40 00 10 00 00 00 00 00", node_id=8) == []  # another node's server
    send(bus, 0x607, H("40 00 10 00"))  # not an 8-byte SDO frame
    assert not [d for i, d in frames(bus, 0.2) if i == 0x587]
    send(bus, 0x000, H("02 07"))  # stopped: only NMT is served
    assert sdo(bus, "40 00 10 00 00 00 00 00") == []
    send(bus, 0x000, H("80 07"))  # pre-operational: SDO again
    assert sdo(bus, "40 00 10 00 00 00 00 00") == ["43 00 10 00 94 01 00 00"]
