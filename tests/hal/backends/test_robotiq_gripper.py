"""The Robotiq 2F driver against its emulator on socket://, byte for byte and under faults.

Expected bytes are the frames of the 2F-85 & 2F-140 instruction manual's Modbus RTU
example (section 4.8): activation, status reads, close / open at full speed and force.
"""
from __future__ import annotations

import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal import registry
from hal.actions import ActionState
from hal.backends.robotiq_gripper import RobotiqGripper, decode_status
from hal.errors import DeviceDisconnected, DeviceFault, DeviceTimeout, ProtocolError
from hal.interfaces import LifecycleState
from hal.registry import BackendContext
from hal.safety import SafetyEnvelope
from sim.devices.robotiq_gripper_emulator import FreeFingers, RobotiqGripperEmulator

H = bytes.fromhex


@pytest.fixture
def emulator():
    em = RobotiqGripperEmulator(FreeFingers(object_width=0.04), activation_s=0.02, motion_s=0.02).start()
    yield em
    em.stop()


@pytest.fixture
def gripper(emulator):
    g = RobotiqGripper("gripper", emulator.url, timeout=1.0, activation_timeout=2.0, motion_timeout=2.0)
    g.configure()
    g.activate()
    yield g
    g.close()


def test_activation_sends_the_manual_frames(emulator, gripper):
    reqs = emulator.requests
    assert reqs[0] == H("09 04 07 D0 00 03 B1 CE")  # configure: the gripper answers a status read
    assert reqs[1] == H("09 10 03 E8 00 03 06 00 00 00 00 00 00 73 30")  # clear rACT
    assert reqs[2] == H("09 10 03 E8 00 03 06 01 00 00 00 00 00 72 E1")  # set rACT
    assert all(r == H("09 04 07 D0 00 03 B1 CE") for r in reqs[3:])  # poll until gSTA = 3
    assert gripper.status().activated


def test_close_and_open_at_full_speed_and_force_are_the_manual_frames(emulator, gripper):
    n = len(emulator.requests)
    r = gripper.close_jaws()
    writes = [q for q in emulator.requests[n:] if q[1] == 0x10]
    assert writes[-1] == H("09 10 03 E8 00 03 06 09 00 00 FF FF FF 42 29")
    assert r.object_detected and r.width == pytest.approx(0.04, abs=0.0005)
    n = len(emulator.requests)
    r = gripper.open()
    writes = [q for q in emulator.requests[n:] if q[1] == 0x10]
    assert writes[-1] == H("09 10 03 E8 00 03 06 09 00 00 00 FF FF 72 19")
    assert not r.object_detected and r.width == pytest.approx(0.085)


def test_status_bytes_of_the_manual_decode():
    s = decode_status(H("B9 00 00 FF BD 00"))  # grasp completed: "09 04 06 B9 00 00 FF BD 00 5C 9A"
    assert (s.gACT, s.gGTO, s.gSTA, s.gOBJ, s.gFLT, s.gPR, s.gPO) == (1, 1, 3, 2, 0, 0xFF, 0xBD)
    assert s.object_detected
    s = decode_status(H("39 00 00 00 BB 10"))  # opening in motion
    assert s.moving and s.gPO == 0xBB and s.gCU == 0x10
    s = decode_status(H("F9 00 00 00 0D 00"))  # opening completed
    assert s.gOBJ == 3 and not s.object_detected
    s = decode_status(H("31 00"[:5] + " 00 00 00 00"))  # activation complete
    assert s.activated


def test_width_maps_to_position_bytes_linearly():
    g = RobotiqGripper("g", "loop://")
    assert g.position_for(0.085) == 0 and g.position_for(0.0) == 255
    assert g.position_for(0.0425) == 128 and g.width_for(255) == 0.0
    assert g.width_for(g.position_for(0.03)) == pytest.approx(0.03, abs=0.085 / 255)
    big = RobotiqGripper("g", "loop://", model="2f-140", open_position=3, closed_position=230)
    assert big.max_width == 0.140 and big.position_for(0.140) == 3 and big.position_for(0.0) == 230
    assert g.force_byte(235.0) == 255 and g.force_byte(20.0) == 0 and g.force_byte(1000) == 255


def test_open_to_a_width_and_read(emulator, gripper):
    r = gripper.open(0.06)
    assert r.width == pytest.approx(0.06, abs=0.085 / 255)
    assert gripper.reading().width == pytest.approx(r.width)


def test_from_config_through_the_registry(emulator):
    cls = registry.lookup("gripper", "robotiq")
    ctx = BackendContext(locations={}, safety=SafetyEnvelope())
    g = cls.from_config("jaws", {"port": emulator.url, "model": "2f-140", "timeout": 0.2}, ctx)
    assert isinstance(g, RobotiqGripper) and g.max_width == 0.140 and g.link.timeout == 0.2
    g.configure()
    g.activate()
    assert g.state is LifecycleState.ACTIVE
    g.close()


# -- faults ------------------------------------------------------------------------------


def test_a_slow_gripper_times_out_within_the_configured_timeout(emulator, gripper):
    gripper.link.timeout = 0.3
    emulator.faults.delay_s = 2.0
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match="gripper: reading: no complete response"):
        gripper.reading()
    assert time.monotonic() - t0 < 1.0
    assert gripper.state is LifecycleState.FAULT
    emulator.faults.delay_s = 0.0
    gripper.link.timeout = 1.0
    gripper.recover()
    assert gripper.reading().width == pytest.approx(0.085)


@pytest.mark.parametrize("fault", ["garbage", "bad_crc"])
def test_garbage_and_bad_crc_are_protocol_errors_and_the_link_resyncs(emulator, gripper, fault):
    emulator.faults.inject(fault)
    with pytest.raises(ProtocolError, match="gripper: reading: "):
        gripper.reading()
    assert gripper.state is LifecycleState.ACTIVE  # the device is fine; the next read works
    assert gripper.reading().width == pytest.approx(0.085)


def test_a_truncated_answer_times_out(emulator, gripper):
    gripper.link.timeout = 0.3
    emulator.faults.inject("truncate")
    with pytest.raises(DeviceTimeout):
        gripper.reading()


def test_disconnect_mid_command_is_disconnected_and_fault_then_recover(emulator, gripper):
    emulator.faults.inject("disconnect")
    with pytest.raises(DeviceDisconnected, match="gripper: close_jaws: serial link"):
        gripper.close_jaws()
    assert gripper.state is LifecycleState.FAULT
    gripper.recover()
    assert gripper.state is LifecycleState.ACTIVE
    assert gripper.close_jaws().object_detected


def test_a_dropped_link_during_a_read_is_reconnected_transparently(emulator, gripper):
    emulator.faults.inject("disconnect")
    assert gripper.reading().width == pytest.approx(0.085)  # a read is safe to repeat
    assert gripper.state is LifecycleState.ACTIVE


def test_no_device_at_all_is_a_timeout_not_a_hang(emulator):
    emulator.faults.inject("silence", 100)
    g = RobotiqGripper("gripper", emulator.url, timeout=0.1)
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match="gripper: configure"):
        g.configure()
    assert time.monotonic() - t0 < 1.0
    assert g.state is LifecycleState.FAULT


def test_nothing_listening_is_disconnected():
    g = RobotiqGripper("gripper", "socket://127.0.0.1:1", timeout=0.1)
    with pytest.raises(DeviceDisconnected, match="gripper: configure"):
        g.configure()


def test_a_fault_the_gripper_reports_is_a_device_fault(emulator, gripper):
    emulator.fault = 0x0A
    with pytest.raises(DeviceFault, match="gFLT 0x0a: under minimum operating voltage"):
        gripper.reading()
    assert gripper.state is LifecycleState.FAULT
    gripper.recover()  # re-activation clears the fault, as on the real gripper
    assert gripper.reading().width == pytest.approx(0.085)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=16))
def test_status_decoder_takes_any_bytes(data):
    try:
        decode_status(data)
    except ProtocolError:
        pass


def test_a_stroke_is_an_action_that_stop_halts_by_clearing_rgto():
    em = RobotiqGripperEmulator(FreeFingers(), activation_s=0.02, motion_s=1.0).start()
    g = RobotiqGripper("gripper", em.url, timeout=1.0, activation_timeout=2.0, motion_timeout=3.0)
    try:
        g.configure()
        g.activate()
        action = g.start_close_jaws()
        deadline = time.monotonic() + 0.4
        while time.monotonic() < deadline:
            assert action.poll() is ActionState.RUNNING  # a poll reads the status at most once, never waits
            time.sleep(0.02)
        n = len(em.requests)
        action.stop()
        assert action.state is ActionState.STOPPED
        assert em.requests[n] == H("09 10 03 E8 00 03 06 01 00 00 FF FF FF 43 61")  # rGTO cleared, rACT kept
        width = g.reading().width
        assert 0.01 < width < 0.08  # stopped part way: neither open nor closed
        time.sleep(0.3)
        assert g.reading().width == pytest.approx(width, abs=0.001)
        assert g.close_jaws().width == pytest.approx(0.0, abs=0.001)  # and it closes when asked again
    finally:
        g.close()
        em.stop()
