"""The safety layer checks whole paths: property tests against a dense sampling of each
path, the gap between two workspace boxes, keep-out boxes, the tool's and the held
object's size, the tilt cone, joint motions through forward kinematics and joint limits."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, event, given, settings
from hypothesis import strategies as st

from hal.errors import HalError, SafetyViolation
from hal.kinematics import ARM_MODELS, SerialArm
from hal.safety import Body, BodyBox, SafetyEnvelope, WorkspaceBox, held_box, rotation, slerp, tool_box
from hal.types import Pose

DOWN = (1.0, 0.0, 0.0, 0.0)  # tool axis pointing down

# the example real cell's two workspace boxes, 5 cm apart along x
EXAMPLE = SafetyEnvelope((WorkspaceBox("bins", (-0.40, -0.75, 0.00), (0.40, 0.75, 0.70)),
                          WorkspaceBox("recognition", (0.45, -0.15, 0.30), (0.75, 0.15, 0.70))), max_speed=0.5)


def refusal(envelope: SafetyEnvelope, start: Pose, target: Pose, body: Body = Body()) -> str:
    try:
        envelope.check_move("arm", "move_to", target, 0.1, start, body)
    except SafetyViolation as exc:
        return exc.detail
    return ""


# -- the cases a user meets -------------------------------------------------------------
def test_a_move_across_the_gap_between_two_workspace_boxes_is_refused():
    start, end = Pose((0.0, 0.0, 0.5), DOWN), Pose((0.6, 0.0, 0.5), DOWN)
    assert "target (0.425" in refusal(EXAMPLE, Pose((0.425, 0, 0.5), DOWN), Pose((0.425, 0, 0.5), DOWN))
    why = refusal(EXAMPLE, start, end)
    assert why.startswith("path leaves every workspace box (bins, recognition) at (0.400, 0.000, 0.500)")
    # over the gap through the overlap-free region is refused; a path that stays in one box passes
    assert refusal(EXAMPLE, start, Pose((0.35, 0.3, 0.2), DOWN)) == ""
    assert refusal(EXAMPLE, Pose((0.5, 0, 0.5), DOWN), Pose((0.7, 0.1, 0.35), DOWN)) == ""


def test_a_refusal_is_not_a_device_fault():
    assert not issubclass(SafetyViolation, HalError)
    exc = SafetyViolation("arm", "move_to", "path leaves every workspace box")
    assert (exc.device, exc.operation, str(exc)) == ("arm", "move_to", "arm: move_to: path leaves every workspace box")


def test_the_tool_and_the_held_object_must_fit_too():
    cell = SafetyEnvelope((WorkspaceBox("cell", (-0.5, -0.5, 0.0), (0.5, 0.5, 0.8)),), max_speed=1.0)
    rod = Body((tool_box((0.05, 0.05, 0.32)),))
    top = Pose((0.0, 0.0, 0.6), DOWN)  # the rod reaches up to 0.92 m: above the 0.8 m ceiling
    assert refusal(cell, top, top) == ""
    assert "outside every workspace box" in refusal(cell, top, top, rod)
    assert refusal(cell, Pose((0, 0, 0.3), DOWN), Pose((0, 0, 0.45), DOWN), rod) == ""
    # a 10 cm object under the cup: the TCP may not go below 0.10 m
    carried = rod.with_box(held_box((0.08, 0.08, 0.10)))
    assert refusal(cell, Pose((0, 0, 0.3), DOWN), Pose((0, 0, 0.12), DOWN), carried) == ""
    assert refusal(cell, Pose((0, 0, 0.3), DOWN), Pose((0, 0, 0.05), DOWN), carried) == \
        "target (0.000, 0.000, 0.050) m is outside every workspace box (cell)"
    # a path from outside in: refused where it starts to be outside
    assert refusal(cell, Pose((0, 0, 0.6), DOWN), Pose((0, 0, 0.3), DOWN), rod) == \
        "path leaves every workspace box (cell) at (0.000, 0.000, 0.600) m"


def test_keep_out_boxes_are_never_entered_along_the_path():
    env = SafetyEnvelope((WorkspaceBox("cell", (-1, -1, 0), (1, 1, 1)),), max_speed=1.0,
                         keep_out=(WorkspaceBox("camera mast", (-0.05, 0.4, 0.0), (0.05, 0.5, 1.0)),))
    why = refusal(env, Pose((-0.5, 0.45, 0.5), DOWN), Pose((0.5, 0.45, 0.5), DOWN))
    assert why == "path (-0.050, 0.450, 0.500) m enters keep-out box 'camera mast'"
    # passing beside it clears it with the TCP alone, not with a 12 cm wide tool
    beside = (Pose((-0.5, 0.35, 0.5), DOWN), Pose((0.5, 0.35, 0.5), DOWN))
    assert refusal(env, *beside) == ""
    assert "keep-out" in refusal(env, *beside, Body((tool_box((0.12, 0.12, 0.1)),)))
    # touching its face is not entering it
    assert refusal(env, Pose((-0.5, 0.39, 0.5), DOWN), Pose((0.5, 0.39, 0.5), DOWN),
                   Body((tool_box((0.02, 0.02, 0.1)),))) == ""


def test_the_tool_axis_stays_within_the_tilt_cone_all_along_a_turn():
    env = SafetyEnvelope((WorkspaceBox("cell", (-1, -1, 0), (1, 1, 1)),), max_speed=1.0, max_tilt_deg=45.0)
    tilted = Pose((0.0, 0.0, 0.5), (math.sin(math.radians(140) / 2), 0.0, 0.0, math.cos(math.radians(140) / 2)))
    assert "tool axis 40.0 deg from straight down (limit 30.0 deg)" == refusal(
        SafetyEnvelope(env.workspaces, 1.0, max_tilt_deg=30.0), tilted, tilted)
    assert refusal(env, Pose((0, 0, 0.5), DOWN), tilted) == ""
    # from 40 deg one way to 40 deg the other turns through straight down: allowed; round the
    # other way (a 280 deg turn is not what slerp does) is never taken
    other = Pose((0.0, 0.0, 0.5), (math.sin(math.radians(220) / 2), 0.0, 0.0, math.cos(math.radians(220) / 2)))
    assert refusal(env, tilted, other) == ""
    horizontal = Pose((0.0, 0.0, 0.5), (math.sin(math.radians(45)), 0.0, 0.0, math.cos(math.radians(45))))
    assert "90.0 deg" in refusal(env, tilted, horizontal)


# -- property tests: the check against a dense sampling of the path ---------------------
coord = st.floats(-1.0, 1.0, allow_nan=False)
near = st.floats(-0.5, 0.5, allow_nan=False)


@st.composite
def boxes(draw, name: str, low: float = 0.05, high: float = 1.0, spread: float = 1.0):
    centre = np.array([draw(coord) for _ in range(3)]) * spread
    half = np.array([draw(st.floats(low, high)) for _ in range(3)]) / 2
    return WorkspaceBox(name, tuple(centre - half), tuple(centre + half))


@st.composite
def bodies(draw):
    n = draw(st.integers(0, 2))
    out = []
    for _ in range(n):
        lo = np.array([draw(st.floats(-0.15, 0.0)) for _ in range(3)])
        size = np.array([draw(st.floats(0.01, 0.15)) for _ in range(3)])
        out.append(BodyBox(tuple(lo), tuple(lo + size)))
    return Body(tuple(out))


@st.composite
def quaternions(draw):
    v = np.array([draw(st.floats(-1, 1)) for _ in range(4)])
    assume(np.linalg.norm(v) > 0.1)
    return tuple(v / np.linalg.norm(v))


def sampled_violation(env: SafetyEnvelope, start: Pose, target: Pose, body: Body, samples: int,
                      grow: float = 0.0) -> bool:
    """The reference: the body's axis-aligned box at each of `samples` poses along the path,
    grown by `grow`, inside one workspace box and clear of every keep-out box?"""
    corners = body.corners()
    for t in np.linspace(0.0, 1.0, samples):
        p = start.xyz + (target.xyz - start.xyz) * t
        c = corners @ rotation(slerp(start.orientation, target.orientation, t)).T
        lo, hi = p + c.min(axis=0) - grow, p + c.max(axis=0) + grow
        if env.workspaces and not any(np.all(lo >= w.lo()) and np.all(hi <= w.hi()) for w in env.workspaces):
            return True
        if any(np.all(lo < k.hi()) and np.all(hi > k.lo()) for k in env.keep_out):
            return True
    return False


@settings(max_examples=150, deadline=None)
@given(ws=st.lists(boxes("w", 0.4, 2.0, 0.4), min_size=1, max_size=3), ko=st.lists(boxes("k", 0.02, 0.4), max_size=2),
       a=st.tuples(near, near, near), b=st.tuples(near, near, near), body=bodies(), q=quaternions())
def test_a_straight_move_is_refused_exactly_when_a_dense_sampling_of_it_breaks_the_envelope(ws, ko, a, b, body, q):
    env = SafetyEnvelope(tuple(ws), max_speed=1.0, keep_out=tuple(ko))
    start, target = Pose(a, q), Pose(b, q)
    # leave out the cases a sampling cannot settle (the path grazes a face): the verdict is
    # the same with the body 0.1 mm larger and smaller
    loose = sampled_violation(env, start, target, body, 2001, grow=-1e-4)
    tight = sampled_violation(env, start, target, body, 2001, grow=1e-4)
    assume(loose == tight)
    refused = bool(env.path_violation(start, target, body))
    event("refused" if refused else "allowed")
    assert refused == loose


@settings(max_examples=100, deadline=None)
@given(ws=st.lists(boxes("w", 0.4, 2.0, 0.4), min_size=1, max_size=3), ko=st.lists(boxes("k", 0.02, 0.4), max_size=2),
       a=st.tuples(near, near, near), b=st.tuples(near, near, near), body=bodies(),
       q0=quaternions(), q1=quaternions())
def test_a_turning_move_that_a_dense_sampling_finds_unsafe_is_always_refused(ws, ko, a, b, body, q0, q1):
    env = SafetyEnvelope(tuple(ws), max_speed=1.0, keep_out=tuple(ko))
    start, target = Pose(a, q0), Pose(b, q1)
    unsafe = sampled_violation(env, start, target, body, 1001)
    event("unsafe" if unsafe else "safe")
    if unsafe:
        assert env.path_violation(start, target, body)


# -- joint motions ----------------------------------------------------------------------
IRB = SerialArm(ARM_MODELS["irb1600-1.45"])


def test_forward_kinematics_of_the_example_arm_at_its_zero_pose():
    # all joints at zero: the wrist centre at x = 0.15 + 0.6, z = 0.4865 + 0.7; the flange 6.5 cm beyond along x
    pose = IRB.tcp_pose(np.zeros(6))
    assert pose.position == pytest.approx((0.150 + 0.600 + 0.065, 0.0, 0.4865 + 0.700), abs=1e-9)
    # the flange frame is ABB's tool0: z out of the flange (forward), x down; RAPID [q1..q4] = [0.7071, 0, 0.7071, 0]
    r = rotation(pose.orientation)
    assert r[:, 2] == pytest.approx((1.0, 0.0, 0.0), abs=1e-9) and r[:, 0] == pytest.approx((0.0, 0.0, -1.0), abs=1e-9)
    # joint 1 turns the whole arm about the vertical axis
    turned = IRB.tcp_pose(np.array([math.pi / 2, 0, 0, 0, 0, 0]))
    assert turned.position == pytest.approx((0.0, 0.815, 1.1865), abs=1e-9)


def test_a_joint_move_that_swings_through_a_keep_out_box_is_refused_though_both_ends_are_clear():
    env = SafetyEnvelope((WorkspaceBox("reach", (-2, -2, -0.5), (2, 2, 2)),), max_speed=1.0,
                         keep_out=(WorkspaceBox("operator side", (-0.3, 0.6, 0.9), (0.3, 1.0, 1.4)),))
    start, end = np.zeros(6), np.array([math.pi, 0, 0, 0, 0, 0])  # a half turn of the base
    for q in (start, end):
        env.check_move("arm", "move_joints", IRB.tcp_pose(q), 0.1)  # both ends are fine
    with pytest.raises(SafetyViolation, match="joint path: path .* enters keep-out box 'operator side'"):
        env.check_joint_move("arm", "move_joints", start, end, IRB)
    # the same half turn the other way round misses it
    env.check_joint_move("arm", "move_joints", start, -end, IRB)


def test_joint_targets_beyond_their_limits_are_refused():
    env = SafetyEnvelope((WorkspaceBox("reach", (-2, -2, -0.5), (2, 2, 2)),), max_speed=1.0)
    with pytest.raises(SafetyViolation, match=r"joint 5 target 120.0 deg is outside its limits \[-115.0, 115.0\]"):
        env.check_joint_move("arm", "move_joints", np.zeros(6), np.radians([0, 0, 0, 0, 120, 0]), IRB)
    with pytest.raises(SafetyViolation, match="expected 6 joint values"):
        env.check_joint_move("arm", "move_joints", np.zeros(6), np.zeros(5), IRB)


@settings(max_examples=40, deadline=None)
@given(q0=st.lists(st.floats(-1.1, 1.1), min_size=6, max_size=6),  # within every joint's limits
       q1=st.lists(st.floats(-1.1, 1.1), min_size=6, max_size=6),
       t=st.floats(0, 1), offset=st.tuples(near, near, near), size=st.floats(0.05, 0.4))
def test_a_joint_move_a_dense_sampling_finds_unsafe_is_always_refused(q0, q1, t, offset, size):
    q0, q1 = np.array(q0), np.array(q1)
    centre = IRB.tcp_pose(q0 + (q1 - q0) * t).xyz + np.array(offset) * 0.5  # near the path, often on it
    ko = WorkspaceBox("k", tuple(centre - size / 2), tuple(centre + size / 2))
    env = SafetyEnvelope((WorkspaceBox("reach", (-2.5, -2.5, -1.0), (2.5, 2.5, 2.5)),), max_speed=1.0,
                         keep_out=(ko,))
    hits = False
    for s in np.linspace(0, 1, 2001):
        p = IRB.tcp_pose(q0 + (q1 - q0) * s).xyz
        if np.all(p > ko.lo()) and np.all(p < ko.hi()):
            hits = True
            break
    event("through the box" if hits else "clear of it")
    if hits:
        with pytest.raises(SafetyViolation):
            env.check_joint_move("arm", "move_joints", q0, q1, IRB)
