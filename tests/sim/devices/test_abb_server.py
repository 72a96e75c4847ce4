"""The emulated ABB controller (SERVER.mod + LOGGER.mod + code 40) on the pybullet cell:
raw bytes in and out, the real driver against it, and every injected fault."""
from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.actions import ActionState
from hal.backends.abb import AbbRapidArm
from hal.errors import DeviceDisconnected, DeviceTimeout, ProtocolError
from hal.interfaces import LifecycleState
from hal.safety import SafetyEnvelope, WorkspaceBox
from hal.types import Pose
from sim.devices.abb_server import AbbServerEmulator

DOWN = (1.0, 0.0, 0.0, 0.0)


@pytest.fixture
def emulator(cube_world):
    made = []

    def make(**kw):
        world = cube_world()
        emu = AbbServerEmulator(world, **kw).start()
        made.append(emu)
        return emu
    yield make
    for e in made:
        e.stop()


def talk(emu, *messages: bytes, wait: float = 2.0) -> list[bytes]:
    """Send each message on one connection; collect each reply (replies have no terminator:
    read until the socket is quiet for a moment)."""
    out = []
    with socket.create_connection(("127.0.0.1", emu.port), timeout=wait) as s:
        for m in messages:
            s.sendall(m)
            s.settimeout(wait)
            data = s.recv(256)
            s.settimeout(0.05)
            try:
                while True:
                    more = s.recv(256)
                    if not more:
                        break
                    data += more
            except socket.timeout:
                pass
            out.append(data)
    return out


def arm_for(emu, **kw):
    safety = SafetyEnvelope((WorkspaceBox("cell", (-1, -1, -0.05), (1, 1, 1)),), max_speed=1.0)
    opts = dict(host="127.0.0.1", port=emu.port, logger_port=emu.logger_port, home=(0.6, 0.0, 0.55),
                reply_timeout=1.0, motion_timeout_margin=5.0, connect_timeout=2.0)
    opts.update(kw)
    arm = AbbRapidArm("arm", safety, **opts)
    arm.configure()
    arm.activate()
    return arm


def test_raw_frames_as_server_mod_answers_them(emulator):
    emu = emulator()
    replies = talk(emu, b"00 #", b"03 #", b"01 +00000.0 +00000.0 +00300.0 +0.00000 +1.00000 +0.00000 +0.00000 #",
                   b"03 #", b"04 #", b"01 +00000.0 #", b"77 #", b"garbage#")
    assert replies[0] == b"0 1 "
    assert replies[1] == b"3 1 600.00 0.00 550.00 0.000 1.000 0.000 0.000"  # the layout's home
    assert replies[2] == b"1 1 "
    assert replies[3] == b"3 1 0.00 0.00 300.00 0.000 1.000 0.000 0.000"
    assert replies[4] == b"4 1 0.00 0.00 0.00 0.00 90.00 0.00"
    assert replies[5] == b"1 0 "   # MoveL with 1 parameter: SERVER_BAD_MSG
    assert replies[6] == b"77 0 "  # DEFAULT: illegal instruction code
    assert replies[7] == b"77 0 "  # ParseMsg fails: the previous code, not ok
    np.testing.assert_allclose(emu.world.effector.position, (0.0, 0.0, 0.3), atol=1e-9)


def test_search_stops_on_the_cube_and_reports_the_stop_pose(emulator):
    emu = emulator()
    arm = arm_for(emu)
    arm.move_to(Pose((0.0, 0.0, 0.2), DOWN))
    t0 = emu.world.time
    hit = arm.guarded_move(Pose((0.0, 0.0, -0.02), DOWN), speed=0.1)
    assert hit.hit and 0.05 < hit.pose.position[2] < 0.07  # the 5 cm cube's top face
    assert hit.travelled == pytest.approx(0.2 - hit.pose.position[2], abs=1e-3)
    assert emu.world.time - t0 == pytest.approx(hit.travelled / 0.1, rel=0.05)  # at the commanded speed
    miss = arm.guarded_move(Pose((0.25, 0.15, 0.1), DOWN), speed=0.5)
    assert not miss.hit and miss.pose.distance_to(Pose((0.25, 0.15, 0.1), DOWN)) < 1e-4
    arm.close()


def test_tool_and_work_object_frames(emulator):
    emu = emulator()
    # the cell frame's origin is 0.5 m along the robot's x; the tool reaches 0.1 m past the physical TCP
    arm = arm_for(emu, work_object=[0.5, 0.0, 0.0, 0, 0, 0, 1], tool=[0.0, 0.0, 0.1, 0, 0, 0, 1])
    arm.move_to(Pose((-0.3, 0.1, 0.4), DOWN))
    # tool axis points down: the commanded TCP is 0.1 m below the effector's own
    np.testing.assert_allclose(emu.world.effector.position, (0.2, 0.1, 0.5), atol=1e-4)
    assert arm.pose().distance_to(Pose((-0.3, 0.1, 0.4), DOWN)) < 1e-4
    arm.close()


def test_logger_stream_reaches_the_driver(emulator):
    emu = emulator(logger_period=0.02)
    arm = arm_for(emu)
    arm.move_to(Pose((0.1, 0.0, 0.4), DOWN))
    deadline = time.monotonic() + 2.0
    got = None
    while time.monotonic() < deadline:
        got = arm.logged_pose()
        if got is not None and got[0].distance_to(Pose((0.1, 0.0, 0.4), DOWN)) < 1e-3:
            break
        time.sleep(0.02)
    assert got is not None and got[0].distance_to(Pose((0.1, 0.0, 0.4), DOWN)) < 1e-3 and got[1] < 1.0
    emu.logger_paused.set()  # a stalled stream: its last record ages
    time.sleep(0.3)
    assert arm.logged_pose()[1] >= 0.25
    arm.close()


def test_delay_is_a_quick_timeout_then_recover(emulator):
    emu = emulator()
    arm = arm_for(emu, reply_timeout=0.3)
    emu.inject("delay", code=3, seconds=1.0)
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match="arm: pose: no reply to get cartesian"):
        arm.pose()
    assert time.monotonic() - t0 < 0.8
    assert arm.state is LifecycleState.FAULT
    arm.recover()
    assert arm.pose().position[2] == pytest.approx(0.55)
    arm.close()


def test_motion_fault_drops_the_socket_and_the_arm_faults(emulator):
    emu = emulator()
    arm = arm_for(emu)
    emu.inject("motion_fault", code=1)
    with pytest.raises(DeviceDisconnected, match="closed the connection during MoveL while the motion ran"):
        arm.move_to(Pose((0.0, 0.0, 0.2), DOWN))
    assert arm.state is LifecycleState.FAULT
    np.testing.assert_allclose(emu.world.effector.position, (0.3, 0.0, 0.375), atol=1e-6)  # stopped half way
    arm.recover()  # the server listens again
    assert arm.move_to(Pose((0.0, 0.0, 0.2), DOWN)).position[2] == pytest.approx(0.2)
    assert emu.connections == 2
    arm.close()


def test_disconnect_mid_command_and_garbage(emulator):
    emu = emulator()
    arm = arm_for(emu)
    emu.inject("disconnect", code=40)
    with pytest.raises(DeviceDisconnected, match="during SearchL"):
        arm.guarded_move(Pose((0.0, 0.0, 0.3), DOWN), speed=0.2)
    np.testing.assert_allclose(emu.world.effector.position, (0.6, 0.0, 0.55), atol=1e-6)  # nothing executed
    arm.recover()
    emu.inject("garbage", code=3, data=b"3 1 \xff\xfe\x00")
    with pytest.raises(ProtocolError, match="not ASCII"):
        arm.pose()
    assert arm.state is LifecycleState.ACTIVE
    assert arm.pose().position[2] == pytest.approx(0.55)  # reconnected on its own
    emu.inject("bad_msg", code=1)
    with pytest.raises(ProtocolError, match="SERVER_BAD_MSG"):
        arm.move_to(Pose((0.0, 0.0, 0.3), DOWN))
    arm.close()


@settings(max_examples=200, deadline=None)
@given(raw=st.binary(max_size=100))
def test_fuzz_the_emulators_parser(raw):
    code, params = AbbServerEmulator._parse(raw, 5)
    assert isinstance(code, int)
    assert params is None or all(np.isfinite(params))


def test_the_server_survives_random_bytes(emulator):
    emu = emulator()
    rng = np.random.default_rng(0)
    with socket.create_connection(("127.0.0.1", emu.port), timeout=1.0) as s:
        for _ in range(20):
            s.sendall(bytes(rng.integers(0, 256, 40, dtype=np.uint8)) + b"#")
        time.sleep(0.2)
    assert talk(emu, b"00 #") == [b"0 1 "]


def test_a_motion_is_an_action_that_polls_and_stops_through_the_stop_channel(emulator):
    emu = emulator(stop_port=0, realtime=True)
    arm = arm_for(emu, stop_port=emu.stop_port)
    try:
        arm.set_speed(0.2)
        start = arm.pose().position
        action = arm.start_move_to(Pose((0.0, 0.0, 0.55), DOWN))  # 0.6 m at 0.2 m/s: 3 s
        time.sleep(0.6)
        assert action.poll() is ActionState.RUNNING  # the tick thread is not blocked by the motion
        logged = action.progress()
        assert logged is not None and logged[0].position[0] < start[0]  # the logger sees it moving
        action.stop()
        assert action.state is ActionState.STOPPED and emu.stops == 1
        stopped = arm.pose().position
        assert 0.05 < stopped[0] < start[0] - 0.05  # stopped on the way, well short of the target
        time.sleep(0.3)
        assert arm.pose().position == pytest.approx(stopped, abs=1e-3)  # and stays there
        assert arm.move_to(Pose((0.6, 0.0, 0.55), DOWN)).position == pytest.approx((0.6, 0.0, 0.55), abs=1e-3)
    finally:
        arm.close()


def test_without_a_stop_channel_stop_waits_for_the_motion_to_end(emulator):
    emu = emulator()
    arm = arm_for(emu)
    try:
        action = arm.start_move_to(Pose((0.3, 0.0, 0.55), DOWN))
        action.stop()
        assert action.state is ActionState.STOPPED
        assert arm.pose().position == pytest.approx((0.3, 0.0, 0.55), abs=1e-3)  # it went all the way
    finally:
        arm.close()
