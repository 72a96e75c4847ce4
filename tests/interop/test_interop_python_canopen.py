"""Held-out check: python-canopen, a third-party CANopen master, against the load-cell emulator.

On a python-can virtual bus, the `canopen` package drives NMT (its heartbeat consumer
reads the node's state), uploads and downloads over SDO (its client decodes our
expedited responses and abort codes), decodes TPDO1 through its own PDO mapping as
REAL32 + UNSIGNED8 + UNSIGNED8, and sees a reboot's boot-up. Skipped where canopen is
not installed (it is pinned in pyproject's `dev` extra).
"""
from __future__ import annotations

import struct
import uuid

import pytest

canopen = pytest.importorskip("canopen", minversion="2.0",
                              reason="canopen (python-canopen) >= 2.0 not installed (pip install -e '.[dev]' pins it)")

from canopen import objectdictionary as odm  # noqa: E402

from sim.devices.canopen_scale_emulator import CANopenScaleEmulator  # noqa: E402
from sim.devices.mtsics_emulator import FixedLoad  # noqa: E402

NODE = 5
IDENTITY = {"vendor_id": 0x12345678, "product_code": 0x00000404, "revision": 0x00010002, "serial_number": 0xDEADBEEF}


def variable(name: str, index: int, subindex: int, data_type: int) -> odm.ODVariable:
    v = odm.ODVariable(name, index, subindex)
    v.data_type = data_type
    return v


def record(name: str, index: int, members: list[tuple[str, int]]) -> odm.ODRecord:
    r = odm.ODRecord(name, index)
    for sub, (member, data_type) in enumerate(members):
        r.add_member(variable(member, index, sub, data_type))
    return r


def master_dictionary() -> canopen.ObjectDictionary:
    """What the master knows of the node: TPDO1's communication and mapping records (set
    locally, not read over SDO: the emulator maps TPDO1 statically) and the mapped values."""
    od = canopen.ObjectDictionary()
    od.add_object(record("TPDO1 communication", 0x1800, [("highest sub-index", odm.UNSIGNED8),
                                                          ("COB-ID", odm.UNSIGNED32),
                                                          ("transmission type", odm.UNSIGNED8)]))
    od.add_object(record("TPDO1 mapping", 0x1A00, [("number of entries", odm.UNSIGNED8)]
                         + [(f"object {i}", odm.UNSIGNED32) for i in (1, 2, 3)]))
    for index, name, data_type in [(0x6000, "net weight", odm.REAL32), (0x6001, "status", odm.UNSIGNED8),
                                   (0x6002, "ack", odm.UNSIGNED8)]:
        od.add_object(variable(name, index, 0, data_type))
    return od


@pytest.fixture
def cell():
    channel = f"pf-{uuid.uuid4().hex[:8]}"
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.05  # its receive thread's poll: disconnect waits for one cycle
    network.connect(interface="virtual", channel=channel, ignore_config=True)
    node = network.add_node(NODE, master_dictionary())
    node.sdo.RESPONSE_TIMEOUT = 1.0  # a loaded 2-core machine
    load = FixedLoad(123.5)
    em = CANopenScaleEmulator(load, channel=channel, node_id=NODE, period=0.01, heartbeat=0.05, **IDENTITY).start()
    yield em, node, load
    em.stop()
    network.disconnect()


def test_nmt_states_through_the_heartbeat(cell):
    em, node, load = cell
    assert node.nmt.wait_for_heartbeat(timeout=1.0) == "PRE-OPERATIONAL"
    node.nmt.state = "OPERATIONAL"
    node.nmt.wait_for_heartbeat(timeout=1.0)
    assert node.nmt.wait_for_heartbeat(timeout=1.0) == "OPERATIONAL"
    node.nmt.state = "STOPPED"
    node.nmt.wait_for_heartbeat(timeout=1.0)
    assert node.nmt.wait_for_heartbeat(timeout=1.0) == "STOPPED"


def test_sdo_upload_of_the_mandatory_objects(cell):
    em, node, load = cell
    assert node.sdo.upload(0x1000, 0) == struct.pack("<I", 0x00000194)  # device type: CiA 404
    assert node.sdo.upload(0x1001, 0) == b"\x00"  # error register: no error
    assert node.sdo.upload(0x1018, 0) == b"\x04"  # identity: 4 entries
    got = [struct.unpack("<I", node.sdo.upload(0x1018, sub))[0] for sub in (1, 2, 3, 4)]
    assert got == list(IDENTITY.values())


@pytest.mark.parametrize("action, code", [
    (lambda n: n.sdo.upload(0x2000, 0), 0x06020000),  # object does not exist
    (lambda n: n.sdo.upload(0x1018, 5), 0x06090011),  # sub-index does not exist
    (lambda n: n.sdo.download(0x1000, 0, b"\x00\x00\x00\x00"), 0x06010002),  # read-only object
    (lambda n: n.sdo.download(0x1018, 4, b"\x01\x00\x00\x00"), 0x06010002),
])
def test_sdo_aborts(cell, action, code):
    em, node, load = cell
    with pytest.raises(canopen.SdoAbortedError) as info:
        action(node)
    assert info.value.code == code


def test_sdo_download_of_the_heartbeat_time(cell):
    em, node, load = cell
    node.sdo.download(0x1017, 0, struct.pack("<H", 200))
    assert em.heartbeat == pytest.approx(0.2)
    assert node.sdo.upload(0x1017, 0) == struct.pack("<H", 200)


def test_tpdo1_decoded_by_the_masters_pdo_mapping(cell):
    em, node, load = cell
    tpdo = node.tpdo[1]
    tpdo.clear()
    tpdo.cob_id = 0x180 + NODE
    for index in (0x6000, 0x6001, 0x6002):
        tpdo.add_variable(index)
    tpdo.enabled = True
    tpdo.subscribe()
    node.nmt.state = "OPERATIONAL"
    assert tpdo.wait_for_reception(timeout=1.0) is not None
    assert tpdo["net weight"].raw == pytest.approx(123.5)
    assert tpdo["status"].raw == 0x01 and tpdo["ack"].raw == 0  # stable, no command yet


def test_a_reboot_is_seen_as_a_boot_up(cell):
    em, node, load = cell
    node.nmt.state = "OPERATIONAL"
    node.nmt.wait_for_heartbeat(timeout=1.0)
    em.reboot()
    node.nmt.wait_for_bootup(timeout=1.0)
    assert node.nmt.wait_for_heartbeat(timeout=1.0) == "PRE-OPERATIONAL"
