"""The ABB RAPID socket driver, byte for byte, against a scripted controller.

Frames are those of robotics/open_abb: requests as its Python client formats them
(abb_node/packages/abb_communications/abb.py: "01 " + "+08.1f" positions + "+08.5f"
quaternion + "#"), replies as RAPID/SERVER.mod composes them
(NumToStr(instructionCode,0) + " " + NumToStr(ok,0) + " " + addString), logger records
as RAPID/LOGGER.mod sends them ("# 0 " + date + " " + time + " " + clock + x y z q1..q4).
"""
from __future__ import annotations

import math
import socket
import threading
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.backends import abb_protocol as proto
from hal.backends.abb import AbbRapidArm
from hal.errors import DeviceDisconnected, DeviceTimeout, ProtectiveStop, ProtocolError, SafetyViolation
from hal.interfaces import LifecycleState
from hal.safety import SafetyEnvelope, WorkspaceBox
from hal.types import Pose, ToolSpec

DOWN = (1.0, 0.0, 0.0, 0.0)  # HAL xyzw: tool axis pointing down


# -- requests: exact bytes ---------------------------------------------------------------
def test_requests_are_open_abb_frames():
    assert proto.encode_ping() == b"00 #"
    assert proto.encode_get_cartesian() == b"03 #"
    assert proto.encode_get_joints() == b"04 #"
    assert proto.encode_close() == b"99 #"
    # abb.py set_cartesian([[500, -100, 300], [0, 1, 0, 0]])
    assert proto.encode_move_l((500, -100, 300), (0, 1, 0, 0)) == \
        b"01 +00500.0 -00100.0 +00300.0 +0.00000 +1.00000 +0.00000 +0.00000 #"
    # abb.py set_joints([0, 0, 0, 0, 90, 0])
    assert proto.encode_move_abs_j((0, 0, 0, 0, 90, 0)) == \
        b"02 +0000.00 +0000.00 +0000.00 +0000.00 +0090.00 +0000.00 #"
    # abb.py set_tool() / set_workobject() defaults: [[0,0,0],[1,0,0,0]]
    assert proto.encode_set_tool((0, 0, 0), (1, 0, 0, 0)) == \
        b"06 +00000.0 +00000.0 +00000.0 +1.00000 +0.00000 +0.00000 +0.00000 #"
    assert proto.encode_set_wobj((0, 0, 0), (1, 0, 0, 0)) == \
        b"07 +00000.0 +00000.0 +00000.0 +1.00000 +0.00000 +0.00000 +0.00000 #"
    # abb.py set_speed() default [100, 50, 50, 50]
    assert proto.encode_set_speed(100, 50, 50, 50) == b"08 +00100.0 +0050.00 +00050.0 +0050.00 #"
    # abb.py set_zone('z1') and set_zone(point_motion=True)
    assert proto.encode_set_zone("z1") == b"09 0 +01.0000 +01.0000 +00.1000 #"
    assert proto.encode_set_zone("fine") == b"09 1 +00.0000 +00.0000 +00.0000 #"
    assert proto.encode_search_l((600, 0, 42.5), (0, 1, 0, 0)) == \
        b"40 +00600.0 +00000.0 +00042.5 +0.00000 +1.00000 +0.00000 +0.00000 #"


def test_messages_stay_under_80_characters():
    worst = proto.encode_move_l((-99999.9, -99999.9, -99999.9), (-1, -1, -1, -1))
    assert len(worst) <= proto.MAX_MESSAGE
    with pytest.raises(ValueError):
        proto.encode_move_l((1e12, 1e12, 1e12), (1, 0, 0, 0))


def test_units_metres_xyzw_to_mm_scalar_first():
    pos, q = proto.to_rapid((0.5, -0.1, 0.3), (1.0, 0.0, 0.0, 0.0))
    assert pos == (500.0, -100.0, 300.0) and q == (0.0, 1.0, 0.0, 0.0)
    back = proto.from_rapid(pos, q)
    assert back == ((0.5, -0.1, 0.3), (1.0, 0.0, 0.0, 0.0))


# -- replies ------------------------------------------------------------------------------
def test_replies_as_server_mod_composes_them():
    assert proto.parse_reply(b"1 1 ", proto.MOVE_L) == proto.Reply(1, True, ())
    r = proto.parse_reply(b"3 1 500.00 -100.00 300.00 0.000 1.000 0.000 0.000", proto.GET_CARTESIAN)
    assert r.data == (500.0, -100.0, 300.0, 0.0, 1.0, 0.0, 0.0)
    r = proto.parse_reply(b"4 1 0.00 0.00 0.00 0.00 90.00 0.00", proto.GET_JOINTS)
    assert r.data[4] == 90.0
    s = proto.parse_search(proto.parse_reply(b"40 1 1 600.00 0.00 42.50 0.0000 1.0000 0.0000 0.0000",
                                             proto.SEARCH_L))
    assert s.hit and s.position_mm == (600.0, 0.0, 42.5)


@pytest.mark.parametrize("raw, code, match", [
    (b"1 0 ", 1, "refused the MoveL message"),        # SERVER_BAD_MSG
    (b"3 1 ", 3, "expected 7"),                        # missing fields
    (b"4 1 0.00 0.00 0.00 0.00 90.00 0.00", 1, "answers code 4, expected 1"),  # out of step
    (b"\xff\xfe", 1, "not ASCII"),
    (b"1 1 \x00", 1, "control characters"),
    (b"hello", 1, "not '<code> <ok> ...'"),
    (b"1 2 ", 1, "not 0 or 1"),
    (b"3 1 1 2 nan 0 1 0 0", 3, "not finite"),
])
def test_bad_replies_are_protocol_errors(raw, code, match):
    with pytest.raises(ProtocolError, match=match):
        proto.parse_reply(raw, code)


def test_reply_framing_without_terminator():
    assert not proto.reply_complete(b"1 1", 0)
    assert proto.reply_complete(b"1 1 ", 0)
    assert proto.reply_complete(b"1 0 ", 7)
    assert not proto.reply_complete(b"3 1 500.00 -100.00", 7)
    assert proto.reply_complete(b"3 1 500.00 -100.00 300.00 0.000 1.000 0.000 0.000", 7)


def test_logger_stream_records():
    stream = (b"# 0 2026-12-13 19:38:42 1.25 600.0 0.0 550.0 0.000 1.000 0.000 0.000"
              b"# 1 2026-12-13 19:38:42 1.35 0.00 0.00 0.00 0.00 90.00 0.00# 0 2026-12")
    records, rest = proto.split_logger_stream(stream)
    assert len(records) == 2 and rest == b"# 0 2026-12"
    cart = proto.parse_logger_record(records[0])
    assert cart.kind == 0 and cart.clock == 1.25 and cart.values[:3] == (600.0, 0.0, 550.0)
    joints = proto.parse_logger_record(records[1])
    assert joints.kind == 1 and joints.values[4] == 90.0


# -- every parser: arbitrary bytes raise nothing but ProtocolError ---------------------------
REPLY_LIKE = st.one_of(
    st.binary(max_size=120),
    st.lists(st.sampled_from([b"1", b"0", b"3", b"40", b"-1.5", b"nan", b"inf", b"1e400", b"#", b" ", b"x",
                              b"500.00", b"\x00", b"\xff"]), max_size=14).map(b" ".join),
)


@settings(max_examples=300, deadline=None)
@given(raw=REPLY_LIKE, code=st.sampled_from(sorted(proto.REPLY_FIELDS)))
def test_fuzz_parse_reply(raw, code):
    try:
        proto.check_partial(raw, code)
    except ProtocolError:
        pass
    try:
        reply = proto.parse_reply(raw, code)
    except ProtocolError:
        return
    assert reply.code == code and len(reply.data) == proto.REPLY_FIELDS[code]
    assert all(math.isfinite(v) for v in reply.data)
    if code == proto.SEARCH_L:
        try:
            proto.parse_search(reply)
        except ProtocolError:
            pass
    proto.reply_complete(raw, proto.REPLY_FIELDS[code])  # never raises either


@settings(max_examples=300, deadline=None)
@given(raw=st.one_of(st.binary(max_size=200), REPLY_LIKE.map(lambda b: b"# " + b)))
def test_fuzz_logger_stream(raw):
    records, rest = proto.split_logger_stream(raw)
    assert len(rest) <= len(raw) + 1
    for rec in records:
        try:
            parsed = proto.parse_logger_record(rec)
        except ProtocolError:
            continue
        assert parsed.kind in (0, 1) and len(parsed.values) in (6, 7)


# -- the driver against a scripted controller ---------------------------------------------------
class FakeController:
    """A TCP server answering each '#'-terminated request with `script(request) -> reply bytes
    | None (no reply) | "drop" (close the socket)`; records every request. `greeting(n)`: bytes
    to send unasked when the n-th connection (from 1) is accepted, or None."""

    def __init__(self, script, greeting=None):
        self.script = script
        self.greeting = greeting or (lambda n: None)
        self.requests: list[bytes] = []
        self.server = socket.socket()
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(4)
        self.server.settimeout(0.1)
        self.port = self.server.getsockname()[1]
        self.accepted = 0
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                conn, _ = self.server.accept()
            except (socket.timeout, OSError):
                continue
            self.accepted += 1
            conn.settimeout(0.1)
            buf = b""
            hello = self.greeting(self.accepted)
            if hello:
                conn.sendall(hello)
            with conn:
                while not self._stop.is_set():
                    try:
                        chunk = conn.recv(1024)
                    except socket.timeout:
                        continue
                    except OSError:
                        break
                    if not chunk:
                        break
                    buf += chunk
                    dropped = False
                    while b"#" in buf:
                        msg, _, buf = buf.partition(b"#")
                        msg += b"#"
                        self.requests.append(msg)
                        answer = self.script(msg)
                        if answer == "drop":
                            dropped = True
                            break
                        if answer is not None:
                            try:
                                conn.sendall(answer)
                            except OSError:  # the client went away
                                dropped = True
                                break
                    if dropped:
                        break

    def close(self):
        self._stop.set()
        self.thread.join(timeout=2)
        self.server.close()


def standard(pose=b"600.00 0.00 550.00 0.000 1.000 0.000 0.000"):
    """A well-behaved SERVER.mod: ok for everything, the given pose for code 3."""
    def script(msg: bytes):
        code = int(msg.split()[0])
        if code == 99:
            return None
        if code == 3:
            return b"3 1 " + pose
        if code == 4:
            return b"4 1 0.00 0.00 0.00 0.00 90.00 0.00"
        if code == 40:
            return b"40 1 1 600.00 0.00 42.50 0.0000 1.0000 0.0000 0.0000"
        return f"{code} 1 ".encode()
    return script


@pytest.fixture
def controller():
    made = []

    def make(script=None, greeting=None):
        c = FakeController(script or standard(), greeting)
        made.append(c)
        return c
    yield make
    for c in made:
        c.close()


def arm_for(ctrl, **kw):
    safety = SafetyEnvelope((WorkspaceBox("cell", (-1, -1, -0.1), (1, 1, 1)),), max_speed=1.0)
    opts = dict(host="127.0.0.1", port=ctrl.port, logger_port=0, home=(0.6, 0.0, 0.55), reply_timeout=0.5,
                motion_timeout_margin=0.5, connect_timeout=1.0)
    opts.update(kw)
    return AbbRapidArm("arm", safety, **opts)


def test_configure_sends_ping_tool_wobj_zone_speed_then_moves_in_mm(controller):
    ctrl = controller()
    arm = arm_for(ctrl, speed=0.25)
    arm.configure()
    arm.activate()
    assert ctrl.requests == [
        b"00 #",
        b"06 +00000.0 +00000.0 +00000.0 +1.00000 +0.00000 +0.00000 +0.00000 #",
        b"07 +00000.0 +00000.0 +00000.0 +1.00000 +0.00000 +0.00000 +0.00000 #",
        b"09 1 +00.0000 +00.0000 +00.0000 #",
        b"08 +00250.0 +0180.00 +00050.0 +0050.00 #",
        b"00 #",
    ]
    del ctrl.requests[:]
    reached = arm.move_to(Pose((0.5, -0.1, 0.3), DOWN))
    # where the arm is (the safety layer checks the path from there), the start of the
    # motion's timeout, the move, where it ended
    assert ctrl.requests == [b"03 #", b"03 #",
                             b"01 +00500.0 -00100.0 +00300.0 +0.00000 +1.00000 +0.00000 +0.00000 #", b"03 #"]
    assert reached.position == (0.6, 0.0, 0.55)  # what the controller reported
    del ctrl.requests[:]
    result = arm.guarded_move(Pose((0.6, 0.0, 0.0), DOWN), speed=0.05)
    assert ctrl.requests[1] == b"08 +00050.0 +0180.00 +00050.0 +0050.00 #"
    assert ctrl.requests[2] == b"40 +00600.0 +00000.0 +00000.0 +0.00000 +1.00000 +0.00000 +0.00000 #"
    assert result.hit and result.pose.position == pytest.approx((0.6, 0.0, 0.0425))
    assert result.travelled == pytest.approx(0.5075)
    assert arm.joints()[4] == pytest.approx(math.pi / 2)
    arm.close()
    deadline = time.monotonic() + 2.0
    while ctrl.requests[-1] != b"99 #" and time.monotonic() < deadline:
        time.sleep(0.01)
    assert ctrl.requests[-1] == b"99 #"


def test_tool_and_work_object_options_are_sent_in_mm_scalar_first(controller):
    ctrl = controller()
    arm = arm_for(ctrl, tool=[0, 0, 0.2, 0, 0, 0, 1], work_object=[0.8, -0.1, 0.05, 0, 0, 1, 0])
    arm.configure()
    assert ctrl.requests[1] == b"06 +00000.0 +00000.0 +00200.0 +1.00000 +0.00000 +0.00000 +0.00000 #"
    assert ctrl.requests[2] == b"07 +00800.0 -00100.0 +00050.0 +0.00000 +0.00000 +0.00000 +1.00000 #"
    arm.close()


def test_unsafe_targets_are_refused_before_any_byte(controller):
    ctrl = controller()
    arm = arm_for(ctrl)
    arm.configure()
    arm.activate()
    n = len(ctrl.requests)
    with pytest.raises(SafetyViolation):
        arm.move_to(Pose((3.0, 0.0, 0.3), DOWN))
    assert len(ctrl.requests) == n
    arm.close()


def test_no_reply_is_a_quick_timeout_and_fault_then_recover_reconnects(controller):
    silent_moves = standard()
    ctrl = controller(lambda m: None if m.startswith(b"01") else silent_moves(m))
    arm = arm_for(ctrl)
    arm.configure()
    arm.activate()
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match=r"arm: move_to: no reply to MoveL from 127\.0\.0\.1:\d+ within") as info:
        arm.move_to(Pose((0.6, 0.0, 0.5), DOWN))  # 5 cm at 1 m/s: 1.5 x 0.05 s + 0.5 s margin
    assert time.monotonic() - t0 < 1.5
    # an e-stop or motion supervision may leave the socket open and the motion unanswered: it latches
    assert isinstance(info.value, ProtectiveStop) and "stopped for safety" in str(info.value)
    assert arm.state is LifecycleState.FAULT
    arm.recover()
    assert arm.state is LifecycleState.ACTIVE and ctrl.accepted == 2
    arm.close()


def test_timeout_is_sized_to_the_move(controller):
    ctrl = controller()
    arm = arm_for(ctrl, motion_timeout_scale=2.0, motion_timeout_margin=1.0, orientation_speed=90.0)
    a, b = Pose((0.0, 0.0, 0.5), DOWN), Pose((0.5, 0.0, 0.5), (0.0, 1.0, 0.0, 0.0))
    assert arm._motion_timeout(a, b, 0.25) == pytest.approx(2.0 * (2.0 + 2.0) + 1.0)  # 0.5 m/0.25, 180 deg/90


def test_socket_dropped_during_a_motion_is_a_clear_arm_fault(controller):
    ok = standard()
    ctrl = controller(lambda m: "drop" if m.startswith(b"01") else ok(m))
    arm = arm_for(ctrl)
    arm.configure()
    arm.activate()
    # a collision or an e-stop as far as the driver can tell: a protective stop, which latches the cell
    with pytest.raises(ProtectiveStop, match="closed the connection during MoveL while the motion ran: "
                                             "the controller drops the socket on a motion fault"):
        arm.move_to(Pose((0.6, 0.0, 0.5), DOWN))
    assert arm.state is LifecycleState.FAULT
    assert "motion fault" in arm.health().detail
    arm.recover()
    assert arm.state is LifecycleState.ACTIVE
    arm.close()


def test_a_reply_owed_to_a_previous_connection_is_skipped_by_connecting_again(controller, caplog):
    """SERVER.mod's error handler RETRYs what a dropped client left (here a SearchL) when the next
    client connects and sends its reply first: the driver connects once more."""
    stray = b"40 1 0 600.00 0.00 42.50 0.0000 1.0000 0.0000 0.0000"
    ctrl = controller(greeting=lambda n: stray if n == 1 else None)
    arm = arm_for(ctrl)
    with caplog.at_level("WARNING", logger="hal.backends.abb"):
        arm.configure()
    arm.activate()
    assert arm.state is LifecycleState.ACTIVE and ctrl.accepted == 2
    assert "connecting again" in caplog.text
    assert arm.pose().position == (0.6, 0.0, 0.55)
    arm.close()


def test_stray_bytes_on_every_connection_are_a_protocol_error_after_one_retry(controller):
    ctrl = controller(greeting=lambda n: b"1 1 ")
    arm = arm_for(ctrl)
    with pytest.raises(ProtocolError, match="arm: configure: reply .* does not start with the code 0"):
        arm.configure()
    assert ctrl.accepted == 2


def test_garbage_is_a_protocol_error_and_the_next_command_reconnects(controller):
    ok = standard()
    garbage = {"left": 1}

    def script(m):
        if m.startswith(b"03") and garbage["left"]:
            garbage["left"] -= 1
            return b"\xde\xad\xbe\xef"
        return ok(m)
    ctrl = controller(script)
    arm = arm_for(ctrl)
    arm.configure()
    arm.activate()
    with pytest.raises(ProtocolError, match="arm: pose: reply .* is not ASCII"):
        arm.pose()
    assert arm.state is LifecycleState.ACTIVE  # a protocol error is not a device fault
    assert arm.pose().position == (0.6, 0.0, 0.55)
    assert ctrl.accepted == 2  # reconnected (and re-sent tool, work object, zone, speed)
    arm.close()


def test_endless_garbage_never_hangs(controller):
    ok = standard()
    ctrl = controller(lambda m: b"x" * 200 if m.startswith(b"03") else ok(m))
    arm = arm_for(ctrl)
    arm.configure()
    arm.activate()
    with pytest.raises(ProtocolError, match="runs past 80 bytes"):
        arm.pose()
    arm.close()


def test_refused_message_is_a_protocol_error(controller):
    ok = standard()
    ctrl = controller(lambda m: b"1 0 " if m.startswith(b"01") else ok(m))
    arm = arm_for(ctrl)
    arm.configure()
    arm.activate()
    with pytest.raises(ProtocolError, match="refused the MoveL message"):
        arm.move_to(Pose((0.6, 0.0, 0.5), DOWN))
    arm.close()


def test_no_controller_is_a_disconnected_error_naming_the_address():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    arm = AbbRapidArm("arm", SafetyEnvelope(), host="127.0.0.1", port=port, logger_port=0, connect_timeout=0.3)
    t0 = time.monotonic()
    with pytest.raises(DeviceDisconnected, match=rf"arm: configure: cannot connect to the RAPID server at "
                                                 rf"127\.0\.0\.1:{port} within 0\.3 s"):
        arm.configure()
    assert time.monotonic() - t0 < 1.0
    assert arm.state is LifecycleState.FAULT


def test_registered_as_arm_abb():
    from hal import registry
    assert registry.lookup("arm", "abb") is AbbRapidArm


# -- tools, joint motions, acceleration, protective stops (issue 15) -------------------------

CUP = ToolSpec("cup", "suction", Pose((0.0, 0.0, 0.32)))
JAWS = ToolSpec("jaws", "gripper", Pose((0.0, 0.0, 0.24), (0.0, 0.0, 0.7071068, 0.7071068)))


def test_declared_tools_are_sent_with_set_tool_and_survive_a_reconnect(controller):
    ctrl = controller()
    arm = arm_for(ctrl)
    arm.declare_tools([CUP, JAWS])
    arm.configure()
    arm.activate()
    assert arm.tools() == ("cup", "jaws") and arm.tool == "cup"
    assert b"06 +00000.0 +00000.0 +00320.0 +1.00000 +0.00000 +0.00000 +0.00000 #" in ctrl.requests
    del ctrl.requests[:]
    arm.set_tool("jaws")
    assert ctrl.requests == [b"06 +00000.0 +00000.0 +00240.0 +0.70711 +0.00000 +0.00000 +0.70711 #"]
    assert arm.tool == "jaws"
    arm.recover()  # a new connection: the jaws' TCP again, not the first tool's
    assert [r for r in ctrl.requests if r.startswith(b"06")][-1].startswith(b"06 +00000.0 +00000.0 +00240.0")
    arm.close()


def test_the_tool_option_and_declared_tools_do_not_mix(controller):
    arm = arm_for(controller(), tool=[0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="both give a TCP"):
        arm.declare_tools([CUP])


def big_cell(**kw) -> SafetyEnvelope:
    return SafetyEnvelope((WorkspaceBox("reach", (-2, -2, -1), (2, 2, 2)),), max_speed=1.0, **kw)


def test_joint_motions_are_checked_through_the_arms_kinematics_before_any_byte(controller):
    ctrl = controller()
    arm = AbbRapidArm("arm", big_cell(), host="127.0.0.1", port=ctrl.port, logger_port=0, reply_timeout=0.5,
                      connect_timeout=1.0, model="irb1600-1.45")
    arm.configure()
    arm.activate()
    del ctrl.requests[:]
    with pytest.raises(SafetyViolation, match=r"joint 5 target 120.0 deg is outside its limits"):
        arm.move_joints([0, 0, 0, 0, math.radians(120), 0])
    assert not any(r.startswith(b"02") for r in ctrl.requests)
    arm.move_joints([0.1, 0, 0, 0, math.radians(90), 0])
    assert b"02 +0005.73 +0000.00 +0000.00 +0000.00 +0090.00 +0000.00 #" in ctrl.requests
    arm.close()


def test_without_kinematics_a_joint_motion_is_refused(controller):
    arm = arm_for(controller())
    arm.configure()
    arm.activate()
    with pytest.raises(SafetyViolation, match="no kinematics"):
        arm.move_joints([0, 0, 0, 0, 0, 0])
    arm.close()


def test_an_acceleration_limit_needs_the_controllers_accset_declared(controller):
    ctrl = controller()
    for accel, match in [(None, "is not declared"), (3.0, "exceeds the limit 2.00")]:
        arm = AbbRapidArm("arm", big_cell(max_acceleration=2.0), host="127.0.0.1", port=ctrl.port, logger_port=0,
                          acceleration=accel)
        with pytest.raises(SafetyViolation, match=match):
            arm.configure()
    assert ctrl.requests == []  # refused before connecting
    arm = AbbRapidArm("arm", big_cell(max_acceleration=2.0), host="127.0.0.1", port=ctrl.port, logger_port=0,
                      acceleration=1.5, reply_timeout=0.5)
    arm.configure()
    arm.close()


def test_a_socket_dropped_during_a_query_is_no_protective_stop(controller):
    ok = standard()
    ctrl = controller(lambda m: "drop" if m.startswith(b"03") else ok(m))
    arm = arm_for(ctrl)
    arm.configure()
    arm.activate()
    with pytest.raises(DeviceDisconnected, match="closed the connection during") as info:
        arm.pose()
    assert not isinstance(info.value, ProtectiveStop)
    arm.close()
