"""The emulated ABB controller (SERVER.mod + LOGGER.mod + code 40) on the pybullet cell:
raw bytes in and out, the real driver against it, and every injected fault.

Exact bytes are what robotics/open_abb RAPID/SERVER.mod (15f4e34f) answers: ParseMsg's
splitting, every CASE of its TEST instructionCode, and its main ERROR handler, which closes
the sockets, waits for the next client and RETRYs the failed instruction there."""
from __future__ import annotations

import math
import socket
import struct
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
from sim.devices.abb_server_mod import MAX_PARAMS, ParamsOverflow, parse_msg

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
            out.append(read_quiet(s, wait, quiet=0.05))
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
    # SERVER.mod's handler RETRYs the MoveL when the driver reconnects: the robot goes on to the
    # target and its "1 1 " reply comes before the ping's; the driver connects once more
    arm.recover()
    assert arm.state is LifecycleState.ACTIVE and emu.connections == 3
    np.testing.assert_allclose(emu.world.effector.position, (0.0, 0.0, 0.2), atol=1e-6)
    assert arm.pose().position == pytest.approx((0.0, 0.0, 0.2), abs=1e-4)
    assert arm.move_to(Pose((0.1, 0.0, 0.2), DOWN)).position[0] == pytest.approx(0.1)
    arm.close()


@pytest.mark.parametrize("search_raises, moved_again, connections", [
    (False, False, 2),  # PICKFIRST_SEARCH.mod drops the client itself: nothing is retried
    (True, True, 3),    # the module before issue #15 RAISEd: SERVER.mod re-ran the SearchL on reconnect
])
def test_a_failed_guarded_move_and_recover(emulator, search_raises, moved_again, connections):
    emu = emulator(search_raises=search_raises)
    arm = arm_for(emu)
    emu.inject("motion_fault", code=40)
    with pytest.raises(DeviceDisconnected, match="closed the connection during SearchL while the motion ran"):
        arm.guarded_move(Pose((0.0, 0.0, 0.2), DOWN), speed=0.5)
    half = emu.world.effector.position.copy()
    np.testing.assert_allclose(half, (0.3, 0.0, 0.375), atol=1e-6)
    arm.recover()
    assert arm.state is LifecycleState.ACTIVE and emu.connections == connections
    where = (0.0, 0.0, 0.2) if moved_again else half
    np.testing.assert_allclose(emu.world.effector.position, where, atol=1e-6)
    assert arm.pose().position == pytest.approx(where, abs=1e-4)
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


FIELD = st.one_of(st.floats(-99999, 99999).map(lambda v: format(v, "+08.1f")), st.sampled_from(["", "abc", "1e3", "-.5"]))


@settings(max_examples=300, deadline=None)
@given(msg=st.one_of(st.binary(max_size=80).map(lambda b: b.decode("latin-1")),
                     st.text(alphabet=" #0123456789.+-eEx", max_size=80)))
def test_fuzz_parse_msg(msg):
    """ParseMsg on anything: a code, a count of -1 (corrupt: the previous code kept) up to 10,
    ten slots; or the params{11} error."""
    try:
        parsed = parse_msg(msg, 5.0, (7.0,) * MAX_PARAMS)
    except ParamsOverflow as overflow:
        assert overflow.parsed.n_params == MAX_PARAMS
        return
    assert -1 <= parsed.n_params <= MAX_PARAMS and len(parsed.params) == MAX_PARAMS
    assert all(math.isfinite(v) for v in (parsed.code, *parsed.params))
    if parsed.n_params == -1:
        assert parsed.code == 5.0


@settings(max_examples=200, deadline=None)
@given(code=st.integers(0, 99), fields=st.lists(FIELD, max_size=MAX_PARAMS))
def test_parse_msg_counts_every_field_and_keeps_the_slots_it_cannot_read(code, fields):
    parsed = parse_msg(f"{code:02d} " + "".join(f + " " for f in fields) + "#", 5.0, (7.0,) * MAX_PARAMS)
    assert parsed.code == code and parsed.n_params == len(fields)
    for i, f in enumerate(fields):
        assert parsed.params[i] == (7.0 if f in ("", "abc") else float(f))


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


# -- byte level: SERVER.mod's ParseMsg, its CASEs, its ERROR handler -------------------------------
HOME_REPLY = b"3 1 600.00 0.00 550.00 0.000 1.000 0.000 0.000"
AT_300 = b"+00000.0 +00000.0 +00300.0 +0.00000 +1.00000 +0.00000 +0.00000"


def read_quiet(s: socket.socket, wait: float = 2.0, quiet: float = 0.2) -> bytes:
    """What arrives within `wait`, read until the socket is quiet for `quiet` s (b"" if nothing)."""
    s.settimeout(wait)
    try:
        data = s.recv(256)
    except socket.timeout:
        return b""
    s.settimeout(quiet)
    try:
        while data:
            more = s.recv(256)
            if not more:
                break
            data += more
    except socket.timeout:
        pass
    return data


def closed_without_reply(s: socket.socket, wait: float = 5.0) -> bool:
    """The server closed (or reset) the connection and sent nothing before."""
    s.settimeout(wait)
    try:
        return s.recv(256) == b""
    except ConnectionResetError:
        return True


def connect(emu) -> socket.socket:
    return socket.create_connection(("127.0.0.1", emu.port), timeout=2.0)


@pytest.mark.parametrize("before, message, reply", [
    # the field before '#' counts only with its space: "7#" ends the loop, 6 fields, not 7
    ((), b"01 " + AT_300 + b"#", b"1 0 "),
    ((), b"00  #", b"0 0 "),                     # two spaces: an empty field, which counts
    ((), b"08  +00100.0 +0050.00 #", b"8 0 "),   # also right after the code: 3 fields
    ((b"03 #",), b"00 ", b"3 0 "),               # no '#': corrupt, answered with the previous code
    ((b"04 #",), b"00#", b"4 0 "),               # no space: the "code" is "00#", no number
    ((), b"1.5 #", b"2 0 "),                     # DEFAULT, and NumToStr(1.5, 0) is "2"
    ((), b"97 #", b"97 0 "),                     # abb.py's (disabled) set_dio: SERVER.mod has no CASE 97
])
def test_parse_msg_forms_answer_as_server_mod(emulator, before, message, reply):
    emu = emulator()
    replies = talk(emu, *before, message)
    assert replies[-1] == reply
    np.testing.assert_allclose(emu.world.effector.position, (0.6, 0.0, 0.55), atol=1e-9)  # nothing moved


def test_a_second_message_in_the_same_receive_is_lost(emulator):
    """ParseMsg reads up to the first '#' only: "00 #03 #" is a ping, the 03 is never answered."""
    emu = emulator()
    with connect(emu) as s:
        s.sendall(b"00 #03 #")
        assert read_quiet(s) == b"0 1 "
        s.sendall(b"04 #")  # the 03 is not waiting anywhere: the next reply answers this
        assert read_quiet(s) == b"4 1 0.00 0.00 0.00 0.00 90.00 0.00"


def test_a_field_that_is_no_number_counts_and_keeps_its_slot(emulator):
    """StrToVal fails on "abc": the field still counts (2 fields: CASE 8's two-value form) and
    params{1} keeps the 250 of the message before."""
    emu = emulator()
    assert talk(emu, b"08 +00250.0 +0060.00 #", b"08 abc +0050.00 #") == [b"8 1 ", b"8 1 "]
    assert (emu.speed_mm_s, emu.v_ori) == (250.0, 50.0)


def test_an_eleventh_field_is_a_rapid_error_each_reconnect_retries(emulator):
    """params{11} of params{10}: main's handler drops the client and RETRYs ParseMsg on the same
    string once the next one connects, which fails again."""
    emu = emulator()
    with connect(emu) as a:
        a.sendall(b"00 1 2 3 4 5 6 7 8 9 10 11 #")
        assert closed_without_reply(a)
    with connect(emu) as b:
        b.sendall(b"00 #")
        assert closed_without_reply(b)
    assert emu.connections == 2


def test_the_buffer_codes_30_to_33(emulator):
    emu = emulator()
    add_1 = b"30 +00100.0 +00000.0 +00300.0 +0.00000 +1.00000 +0.00000 +0.00000 #"
    add_2 = b"30 +00200.0 +00050.0 +00300.0 +0.00000 +1.00000 +0.00000 +0.00000 #"
    t0 = emu.world.time
    replies = talk(emu, b"31 #", b"32 #", add_1, b"08 +00050.0 +0050.00 #", add_2, b"32 #", b"33 #", b"03 #",
                   b"31 #", b"32 #", b"30 +00100.0 #", b"32 1 #")
    assert replies == [b"31 1 ", b"32 1 0.00", b"30 1 ", b"8 1 ", b"30 1 ", b"32 1 2.00", b"33 1 ",
                       b"3 1 200.00 50.00 300.00 0.000 1.000 0.000 0.000", b"31 1 ", b"32 1 0.00", b"30 0 ",
                       b"32 0 "]
    assert int(float(replies[5].split()[2])) == 2  # open_abb abb.py buffer_len: int(float(data[2]))
    # each buffered target moves at the speed it was added with: 559 mm at 100 mm/s, 112 mm at 50
    assert emu.world.time - t0 == pytest.approx(math.hypot(500, 250) / 100 + math.hypot(100, 50) / 50, rel=0.03)


def test_the_circle_codes_35_and_36(emulator):
    emu = emulator()
    assert talk(emu, b"01 +00100.0 +00000.0 +00300.0 +0.00000 +1.00000 +0.00000 +0.00000 #") == [b"1 1 "]
    t0 = emu.world.time
    replies = talk(emu, b"35 +00150.0 +00050.0 +00300.0 +0.00000 +1.00000 +0.00000 +0.00000 #",
                   b"36 +00200.0 +00000.0 +00300.0 +0.00000 +1.00000 +0.00000 +0.00000 #", b"03 #",
                   b"35 +00150.0 #")
    assert replies == [b"35 1 ", b"36 1 ", b"3 1 200.00 0.00 300.00 0.000 1.000 0.000 0.000", b"35 0 "]
    # half a circle of radius 50 mm at 100 mm/s (the straight line would take 1 s)
    assert emu.world.time - t0 == pytest.approx(math.pi * 50 / 100, rel=0.06)


def test_external_axes_and_robot_info_codes_5_34_98(emulator):
    emu = emulator()
    replies = talk(emu, b"05 #", b"34 +0100.00 +0000.00 +0000.00 +0000.00 +0000.00 +0000.00 #", b"05 #",
                   b"98 #", b"05 1 #")
    # no external axis: 9E9, cut by StrPart(NumToStr(...,2),1,8)
    assert replies[0] == b"5 1 90000000 90000000 90000000 90000000 90000000 90000000"
    assert replies[1:3] == [b"34 1 ", b"5 1 100.00 0.00 0.00 0.00 0.00 0.00"]
    assert replies[3].startswith(b"98 1 ") and len(replies[3][5:].split(b"*")) == 3  # abb.py get_robotinfo
    assert replies[4] == b"5 0 "


SEARCH_TO_200 = b"40 +00000.0 +00000.0 +00200.0 +0.00000 +1.00000 +0.00000 +0.00000 #"


def test_a_search_error_raised_to_server_mod_moves_again_for_the_next_client(emulator):
    """PICKFIRST_SEARCH.mod before issue #15 RAISEd motion errors: SERVER.mod's handler dropped the
    client and RETRYed PickfirstSearch as soon as another connected, a new SearchL to the old
    target, and sent its reply as that connection's first bytes, before any request."""
    emu = emulator(search_raises=True)
    emu.inject("motion_fault", code=40)
    with connect(emu) as a:
        a.sendall(SEARCH_TO_200)
        assert closed_without_reply(a)
    np.testing.assert_allclose(emu.world.effector.position, (0.3, 0.0, 0.375), atol=1e-6)  # stopped half way
    with connect(emu) as b:
        assert read_quiet(b, wait=5.0) == b"40 1 0 0.00 0.00 200.00 0.0000 1.0000 0.0000 0.0000"
        np.testing.assert_allclose(emu.world.effector.position, (0.0, 0.0, 0.2), atol=1e-6)  # it moved


def test_the_search_module_drops_the_client_on_an_error_and_nothing_is_retried(emulator):
    emu = emulator()
    emu.inject("motion_fault", code=40)
    with connect(emu) as a:
        a.sendall(SEARCH_TO_200)
        assert closed_without_reply(a)
    with connect(emu) as b:
        assert read_quiet(b, wait=1.0) == b""  # no stray reply
        np.testing.assert_allclose(emu.world.effector.position, (0.3, 0.0, 0.375), atol=1e-6)  # no new search
        b.sendall(b"00 #")
        assert read_quiet(b) == b"0 1 "


def test_a_movel_stopped_by_a_motion_error_goes_on_for_the_next_client(emulator):
    """SERVER.mod's own RETRY (CASE 1 is upstream's): the MoveL runs again once a client connects,
    and its reply is that connection's first bytes."""
    emu = emulator()
    emu.inject("motion_fault", code=1)
    with connect(emu) as a:
        a.sendall(b"01 +00000.0 +00000.0 +00200.0 +0.00000 +1.00000 +0.00000 +0.00000 #")
        assert closed_without_reply(a)
    np.testing.assert_allclose(emu.world.effector.position, (0.3, 0.0, 0.375), atol=1e-6)
    with connect(emu) as b:
        assert read_quiet(b, wait=5.0) == b"1 1 "
        np.testing.assert_allclose(emu.world.effector.position, (0.0, 0.0, 0.2), atol=1e-6)


def test_a_reply_the_client_reset_goes_to_the_next_client(emulator):
    """SocketSend on a reset connection fails (ERR_SOCK_CLOSED): the handler RETRYs the send on
    the next connection."""
    emu = emulator()
    emu.inject("delay", code=3, seconds=0.3)
    a = connect(emu)
    a.sendall(b"03 #")
    a.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    a.close()  # a reset, not a FIN
    with connect(emu) as b:
        assert read_quiet(b) == HOME_REPLY
        b.sendall(b"00 #")
        assert read_quiet(b) == b"0 1 "
