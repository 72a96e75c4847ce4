"""The safety envelope: every arm motion is checked here, along its whole path, before
anything is sent.

A deployment declares workspace boxes, keep-out boxes, speed and acceleration limits and
a cone the tool axis must stay in (`[safety]`). `hal.interfaces.Arm` calls `check_move`
for every Cartesian motion and `check_joint_move` for every joint motion of every
backend, so a new backend cannot forget it.

The rule, at every point of a motion's path (not only its end):

- the *moving body* (the tool's box and, while something is held, the held object's box,
  both fixed to the tool centre point) is bounded by its axis-aligned box in the cell
  frame at that pose; that box lies inside one workspace box, and overlaps no keep-out
  box;
- the tool axis (the TCP's z axis) is within `max_tilt_deg` of straight down.

A straight-line (Cartesian) motion interpolates the position linearly and the
orientation by slerp, as the controllers do. Checked exactly for a constant orientation:
the moving box is then a translating box, and a translating box stays inside a box (or
clear of one) exactly when its reference point's segment stays inside the box shrunk
(or clear of the box grown) by the body's extent, a slab test. When the orientation
turns, the path is cut where it turns by at most `TURN_STEP_RAD` and each piece is
checked with the union of the body's boxes at its ends, grown by what the body can swing
out between them: conservative, never lax. A joint motion is cut into pieces of at most
`JOINT_STEP_RAD` per joint, each piece's ends put through the arm's forward kinematics,
and the pieces checked in the same way, grown by how far the body can move in a piece
(so the curve between the ends is covered).

A refusal raises `SafetyViolation`, which is not a device fault: nothing was sent, and
reconnecting would change nothing (the tree abandons the candidate, docs/safety.md).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hal.errors import SafetyViolation
from hal.types import Pose

TURN_STEP_RAD = math.radians(5.0)  # a turning motion is checked in pieces of at most this rotation
JOINT_STEP_RAD = math.radians(0.25)  # a joint motion is checked in pieces of at most this per joint
_EPS = 1e-9


@dataclass(frozen=True)
class WorkspaceBox:
    """An axis-aligned box of the cell frame: a workspace (the moving body stays inside one)
    or a keep-out zone (it never enters one)."""

    name: str
    min: tuple[float, float, float]
    max: tuple[float, float, float]

    def __post_init__(self) -> None:
        if any(not (lo < hi) for lo, hi in zip(self.min, self.max)):
            raise ValueError(f"box {self.name!r}: min {self.min} must be below max {self.max} on every axis")

    def contains(self, point: np.ndarray, margin: float = 1e-9) -> bool:
        p = np.asarray(point, dtype=float)
        return bool(np.all(p >= np.asarray(self.min) - margin) and np.all(p <= np.asarray(self.max) + margin))

    def lo(self) -> np.ndarray:
        return np.asarray(self.min, dtype=float)

    def hi(self) -> np.ndarray:
        return np.asarray(self.max, dtype=float)


KeepOutBox = WorkspaceBox


@dataclass(frozen=True)
class BodyBox:
    """A box fixed to the tool centre point, in the TCP frame (z along the tool axis,
    pointing out of the tool): the tool itself reaches back towards the flange (z < 0),
    a held object hangs beyond the TCP (z > 0)."""

    min: tuple[float, float, float]
    max: tuple[float, float, float]

    def corners(self) -> np.ndarray:
        lo, hi = np.asarray(self.min, dtype=float), np.asarray(self.max, dtype=float)
        return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]]
                         for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def tool_box(extent: Sequence[float]) -> BodyBox:
    """The box of a tool `extent` = (x, y, length): centred on the tool axis, from the TCP
    back `length` metres towards the flange."""
    x, y, length = (float(v) for v in extent)
    return BodyBox((-x / 2, -y / 2, -length), (x / 2, y / 2, 0.0))


def held_box(extent: Sequence[float]) -> BodyBox:
    """The box of a held object `extent` = (x, y, depth): centred on the tool axis, from the
    TCP out `depth` metres along it (below a cup pointing down)."""
    x, y, depth = (float(v) for v in extent)
    return BodyBox((-x / 2, -y / 2, 0.0), (x / 2, y / 2, depth))


def rotation(q: Sequence[float]) -> np.ndarray:
    """3x3 rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def slerp(q0: Sequence[float], q1: Sequence[float], t: float) -> np.ndarray:
    """The orientation a fraction `t` of the way from q0 to q1 (the shorter way round)."""
    a, b = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
    d = float(np.dot(a, b))
    if d < 0.0:
        b, d = -b, -d
    if d > 1.0 - 1e-12:
        q = a + t * (b - a)
        return q / np.linalg.norm(q)
    theta = math.acos(min(1.0, d))
    return (math.sin((1 - t) * theta) * a + math.sin(t * theta) * b) / math.sin(theta)


def _turn(q0: Sequence[float], q1: Sequence[float]) -> float:
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(q0, q1)))))


def segment_inside(p0: np.ndarray, p1: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[float, float] | None:
    """The part [t0, t1] of the segment p0 + t (p1 - p0), t in [0, 1], inside the box
    [lo, hi] (closed), or None when it misses the box: the slab test."""
    t0, t1 = 0.0, 1.0
    d = p1 - p0
    for axis in range(3):
        if abs(d[axis]) < _EPS:
            if p0[axis] < lo[axis] - _EPS or p0[axis] > hi[axis] + _EPS:
                return None
            continue
        a, b = (lo[axis] - p0[axis]) / d[axis], (hi[axis] - p0[axis]) / d[axis]
        if a > b:
            a, b = b, a
        t0, t1 = max(t0, a), min(t1, b)
        if t0 > t1 + _EPS:
            return None
    return t0, t1


def _covered(intervals: list[tuple[float, float]]) -> float | None:
    """The first t in [0, 1] no interval covers, or None when they cover all of it."""
    reach = 0.0
    for a, b in sorted(intervals):
        if a > reach + 1e-7:
            return reach
        reach = max(reach, b)
    return None if reach >= 1.0 - 1e-7 else reach


@dataclass(frozen=True)
class Body:
    """What moves with the TCP: boxes in the TCP frame. Empty: the TCP alone, a point."""

    boxes: tuple[BodyBox, ...] = ()

    def corners(self) -> np.ndarray:
        if not self.boxes:
            return np.zeros((1, 3))
        return np.concatenate([b.corners() for b in self.boxes])

    def reach(self) -> float:
        """The farthest any part of the body is from the TCP."""
        return float(np.max(np.linalg.norm(self.corners(), axis=1)))

    def extent(self, q: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """The body's axis-aligned box relative to the TCP at orientation q: (low, high) offsets."""
        c = self.corners() @ rotation(q).T
        return c.min(axis=0), c.max(axis=0)

    def with_box(self, box: BodyBox | None) -> "Body":
        return self if box is None else Body(self.boxes + (box,))


@dataclass(frozen=True)
class SafetyEnvelope:
    workspaces: tuple[WorkspaceBox, ...] = field(default_factory=tuple)
    max_speed: float = 0.5  # m/s, tool centre point
    max_acceleration: float | None = None  # m/s^2, tool centre point (Arm: backends apply it or refuse)
    keep_out: tuple[WorkspaceBox, ...] = field(default_factory=tuple)
    max_tilt_deg: float | None = None  # the tool axis within this of straight down (None: any orientation)
    # after a protective stop (collision, e-stop): "latch" (wait for an operator's ack) or
    # "auto-resume" (reconnect at once: for emulators and tests, never for a real cell)
    protective_stop: str = "latch"

    # -- public checks ---------------------------------------------------------------
    def check_move(self, device: str, operation: str, target: Pose, speed: float, start: Pose | None = None,
                   body: Body | None = None) -> None:
        """Raise SafetyViolation unless the straight-line motion from `start` to `target` at
        `speed`, carrying `body`, stays in the envelope all the way (only the end point when
        the start is unknown)."""
        self.check_pose(device, operation, target)
        self.check_speed(device, operation, speed)
        body = body or Body()
        why = self.path_violation(target, target, body)  # the end first: the plainest refusal
        if not why and start is not None:
            why = self.path_violation(start, target, body)
        if why:
            raise SafetyViolation(device, operation, why)

    def check_joint_move(self, device: str, operation: str, start: Sequence[float], target: Sequence[float],
                         kinematics: "Kinematics", body: Body | None = None) -> None:
        """Raise SafetyViolation unless the joint motion `start` -> `target` (radians) keeps
        every joint within its limits and the body in the envelope all along its path."""
        q0, q1 = np.asarray(start, dtype=float), np.asarray(target, dtype=float)
        if q0.shape != q1.shape or q1.shape != (kinematics.dof,):
            raise SafetyViolation(device, operation, f"expected {kinematics.dof} joint values, got {len(q1)}")
        if not np.all(np.isfinite(q1)):
            raise SafetyViolation(device, operation, f"joint target {tuple(q1)} is not finite")
        for i, (value, (lo, hi)) in enumerate(zip(q1, kinematics.limits)):
            if not lo - 1e-9 <= value <= hi + 1e-9:
                raise SafetyViolation(device, operation, f"joint {i + 1} target {math.degrees(value):.1f} deg is "
                                                         f"outside its limits [{math.degrees(lo):.1f}, "
                                                         f"{math.degrees(hi):.1f}] deg")
        body = body or Body()
        pieces = max(1, int(math.ceil(float(np.max(np.abs(q1 - q0))) / JOINT_STEP_RAD)))
        step = (q1 - q0) / pieces
        margin = kinematics.sweep(step, body)  # how far the curve strays from each straight piece
        poses = [kinematics.tcp_pose(q0 + step * k) for k in range(pieces + 1)]
        for a, b in zip(poses, poses[1:]):
            why = self.path_violation(a, b, body, margin=margin)
            if why:
                raise SafetyViolation(device, operation, f"joint path: {why}")

    def check_pose(self, device: str, operation: str, target: Pose) -> None:
        if not np.all(np.isfinite(target.xyz)) or not np.all(np.isfinite(target.orientation)):
            raise SafetyViolation(device, operation, f"target {target.position} is not finite")
        norm = float(np.linalg.norm(target.orientation))
        if abs(norm - 1.0) > 1e-3:  # the checks would see another orientation than the arm goes to
            raise SafetyViolation(device, operation, f"orientation {tuple(target.orientation)} is not a unit "
                                                     f"quaternion (norm {norm:.4f})")

    def check_speed(self, device: str, operation: str, speed: float) -> None:
        if not (speed > 0.0) or not np.isfinite(speed):
            raise SafetyViolation(device, operation, f"speed {speed} m/s must be a positive number")
        if speed > self.max_speed + 1e-12:
            raise SafetyViolation(
                device, operation, f"speed {speed:.3f} m/s exceeds the limit {self.max_speed:.3f} m/s"
            )

    def check_acceleration(self, device: str, operation: str, acceleration: float) -> None:
        if self.max_acceleration is not None and acceleration > self.max_acceleration + 1e-12:
            raise SafetyViolation(device, operation, f"acceleration {acceleration:.2f} m/s^2 exceeds the limit "
                                                     f"{self.max_acceleration:.2f} m/s^2")

    # -- the path ----------------------------------------------------------------------
    def path_violation(self, start: Pose, target: Pose, body: Body, margin: float = 0.0) -> str:
        """Why the straight-line motion breaks the envelope ("" when it does not)."""
        turn = _turn(start.orientation, target.orientation)
        pieces = max(1, int(math.ceil(turn / TURN_STEP_RAD)))
        swing = body.reach() * (turn / pieces) / 2.0 if turn > 1e-12 else 0.0  # how far a part bulges between ends
        p0, p1 = start.xyz, target.xyz
        for k in range(pieces):
            qa, qb = slerp(start.orientation, target.orientation, k / pieces), \
                slerp(start.orientation, target.orientation, (k + 1) / pieces)
            for q in (qa, qb) if k == 0 else (qb,):
                why = self._tilt(q)
                if why:
                    return why
            lo_a, hi_a = body.extent(qa)
            lo_b, hi_b = body.extent(qb)
            grow = swing + margin
            lo, hi = np.minimum(lo_a, lo_b) - grow, np.maximum(hi_a, hi_b) + grow
            a, b = p0 + (p1 - p0) * k / pieces, p0 + (p1 - p0) * (k + 1) / pieces
            why = self._segment(a, b, lo, hi)
            if why:
                return why
        return ""

    def _tilt(self, q: np.ndarray) -> str:
        if self.max_tilt_deg is None:
            return ""
        axis = rotation(q)[:, 2]
        tilt = math.degrees(math.acos(float(np.clip(-axis[2], -1.0, 1.0))))
        if tilt > self.max_tilt_deg + 1e-6:
            return f"tool axis {tilt:.1f} deg from straight down (limit {self.max_tilt_deg:.1f} deg)"
        return ""

    def _segment(self, a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> str:
        """A box [a + lo, a + hi] translated to [b + lo, b + hi]: inside one workspace and
        clear of every keep-out box all the way? (Touching a keep-out box is not entering it.)"""
        point = bool(np.allclose(a, b, atol=1e-12))
        for box in self.keep_out:
            hit = segment_inside(a, b, box.lo() - hi + 1e-7, box.hi() - lo - 1e-7)
            if hit is not None:
                x, y, z = a + (b - a) * hit[0]
                what = "target" if point else "path"
                return f"{what} ({x:.3f}, {y:.3f}, {z:.3f}) m enters keep-out box {box.name!r}"
        if not self.workspaces:
            return ""
        inside = []
        for box in self.workspaces:
            shrunk_lo, shrunk_hi = box.lo() - lo, box.hi() - hi
            if np.any(shrunk_lo > shrunk_hi):
                continue  # the body does not fit in this box at all
            part = segment_inside(a, b, shrunk_lo, shrunk_hi)
            if part is not None:
                inside.append(part)
        gap = _covered(inside)
        if gap is None:
            return ""
        x, y, z = a + (b - a) * gap
        names = ", ".join(box.name for box in self.workspaces)
        if point:
            return f"target ({x:.3f}, {y:.3f}, {z:.3f}) m is outside every workspace box ({names})"
        return f"path leaves every workspace box ({names}) at ({x:.3f}, {y:.3f}, {z:.3f}) m"


class Kinematics:
    """An arm's forward kinematics and joint limits, for the joint-motion check
    (hal/kinematics.py has the serial arms).

    `tcp_pose(q)`: the TCP pose in the cell frame for joint values q (radians);
    `limits`: ((low, high), ...) radians; `dof`; `sweep(dq, body)`: how far any part of
    `body` may move while the joints move by dq (the margin of each piece of a joint path)."""

    dof: int
    limits: tuple[tuple[float, float], ...]

    def tcp_pose(self, q: np.ndarray) -> Pose:
        raise NotImplementedError

    def sweep(self, dq: np.ndarray, body: Body) -> float:
        raise NotImplementedError
