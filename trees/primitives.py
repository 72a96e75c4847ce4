"""The four motion primitives of the ARC 2017 system, each a distinct guarded motion.

    suction down   approach along the surface normal (within 40 degrees of up),
                   guarded move to contact, vacuum on; the seal flag decides
    suction side   a tilted approach at a fixed angle below horizontal, from the side
                   the surface faces: flat objects leaning on a wall, upright faces
    grasp down     jaws turned to the proposal's angle about gravity, opened to its
                   width plus a margin, guarded descent to the grasp depth, close;
                   the fingers stopping on something decides
    flush grasp    jaws fully open, closing across the nearest bin wall, the wall-side
                   finger slid down along the wall (`flush_clearance` off it) into the gap
                   between wall and object, close. It picks objects too close to a wall
                   for the baseline's grasp down (which assumes 3.6 cm fingers beside the
                   object); the gap must still take one finger (1.2 cm in sim)

A primitive is told one proposal and returns an `Outcome`; it does not talk to the
planner (the pick behaviour does). `waypoints()` are the poses a primitive will aim
at, so an approach the safety envelope refuses is rejected before anything moves.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hal.actions import Routine
from hal.cell import Cell
from hal.types import Pose
from perception.types import FLUSH_GRASP, GRASP_DOWN, SUCTION_DOWN, SUCTION_SIDE
from trees.context import MotionSettings
from trees.motion import DOWN, above, orientation_for_axis, pose_along, turned_about_z
from trees.tools import GRIPPER_TOOL, SUCTION_TOOL, stop_holding, use_tool

#: Orientation of the jaws pointing down with their fingers closing along world y.
_JAWS_DOWN = orientation_for_axis(DOWN)


@dataclass(frozen=True)
class Outcome:
    """How one try of a primitive went."""

    success: bool
    reason: str  # "sealed", "grasped", or why not: "no contact", "no seal", "closed on nothing"
    contact: Pose | None  # tool pose when it met the object
    axis: tuple[float, float, float]  # approach direction (the way back out is against it)
    reading: float  # vacuum kPa (suction) or finger gap in metres (jaws)
    aborted: bool = False  # stopped before trying: something was in the way down to the spot


@dataclass(frozen=True)
class Place:
    """Where the picking happens: the source bin's floor and inner walls (metres)."""

    floor_z: float
    x: tuple[float, float]
    y: tuple[float, float]

    @staticmethod
    def of(cell: Cell, location: str) -> "Place":
        loc = cell.locations[location]
        cx, cy, cz = loc.center
        sx, sy = loc.size
        return Place(float(cz), (cx - sx / 2, cx + sx / 2), (cy - sy / 2, cy + sy / 2))


def descend_to(cell: Cell, pre: Pose, motion: MotionSettings) -> Routine:
    """Down from travel height to the pre-approach pose, guarded: True if the way was clear.

    Something in the way (a taller neighbour, the arm's own tool over a wall) stops the
    tool instead of being pushed or knocked out of the bin; the tool goes back up.
    """
    result = yield cell.arm.start_guarded_move(pre, motion.descend_speed)
    if result.hit:
        yield cell.arm.start_move_to(above(result.pose.xyz, motion.safe_z, DOWN))
        return False
    return True


BLOCKED = "approach blocked"
LEAK = "leak"  # the planner's name for it (executive.planner.LEAK)


def overshoot_above_floor(target: np.ndarray, axis: np.ndarray, overshoot: float, floor_z: float,
                          clearance: float = 0.002) -> float:
    """How far past the surface a guarded approach may aim without aiming into the bin floor."""
    down = -float(axis[2])
    if down <= 1e-6:
        return overshoot
    room = (float(target[2]) - floor_z - clearance) / down
    return float(np.clip(room, 0.0, overshoot))


# -- suction ------------------------------------------------------------------------------
def suction_axis(proposal, motion: MotionSettings) -> np.ndarray:
    """Suction down: against the surface normal, so the cup meets the surface square on.
    Suction side: from the side the surface faces, tilted `side_tilt_deg` below horizontal
    (a fixed angle, as the ARC gripper's side-facing cup)."""
    n = np.asarray(proposal.normal, dtype=float)
    n = n / np.linalg.norm(n)
    if proposal.primitive != SUCTION_SIDE:
        return -n
    horizontal = np.array([-n[0], -n[1], 0.0])
    if np.linalg.norm(horizontal) < 1e-6:  # a level surface classed as side: come from above
        return -n
    horizontal /= np.linalg.norm(horizontal)
    tilt = math.radians(motion.side_tilt_deg)
    return np.array([horizontal[0] * math.cos(tilt), horizontal[1] * math.cos(tilt), -math.sin(tilt)])


class SuctionPrimitive:
    """Suction down and suction side: they differ only in the approach axis."""

    tool = SUCTION_TOOL

    def __init__(self, name: str) -> None:
        self.name = name

    def _targets(self, proposal, motion: MotionSettings, place: Place) -> tuple[np.ndarray, Pose, Pose]:
        axis = suction_axis(proposal, motion)
        target = np.asarray(proposal.position, dtype=float)
        pre = pose_along(target, axis, motion.approach_distance)
        goal = pose_along(target, axis, -overshoot_above_floor(target, axis, motion.approach_overshoot,
                                                                 place.floor_z))
        return axis, pre, goal

    def waypoints(self, proposal, motion: MotionSettings, place: Place) -> list[Pose]:
        _, pre, goal = self._targets(proposal, motion, place)
        return [pre, goal]

    def execute(self, cell: Cell, proposal, motion: MotionSettings, place: Place) -> Routine:
        """A routine (yields the actions it starts); returns the Outcome."""
        arm, suction = cell.arm, cell.suction
        axis, pre, goal = self._targets(proposal, motion, place)
        yield arm.start_move_to(above(arm.pose().xyz, motion.safe_z))
        yield from use_tool(cell, self.tool, motion)
        yield arm.start_move_to(above(pre.xyz, motion.safe_z, axis))
        axis_t = tuple(float(v) for v in axis)
        if not (yield from descend_to(cell, pre, motion)):
            return Outcome(False, BLOCKED, None, axis_t, 0.0, aborted=True)  # type: ignore[arg-type]
        result = yield arm.start_guarded_move(goal, motion.approach_speed)
        if not result.hit:
            yield arm.start_move_to(pre)
            return Outcome(False, "no contact", None, axis_t, 0.0)  # type: ignore[arg-type]
        reading = yield suction.start_on()
        if reading.sealed:
            return Outcome(True, "sealed", result.pose, axis_t, reading.vacuum_kpa)  # type: ignore[arg-type]
        yield from stop_holding(cell)
        yield arm.start_move_to(pre)
        # some vacuum but no seal: air leaks through the surface itself (porous, perforated)
        reason = LEAK if reading.vacuum_kpa >= motion.leak_kpa else "no seal"
        return Outcome(False, reason, None, axis_t, reading.vacuum_kpa)  # type: ignore[arg-type]


# -- parallel jaws ------------------------------------------------------------------------
def jaw_orientation(angle: float) -> tuple[float, float, float, float]:
    """Jaws pointing down whose fingers close along `angle` (radians about z from +x)."""
    # pointing down, the fingers close along world y; turn that onto the wanted direction
    return turned_about_z(_JAWS_DOWN, angle - math.pi / 2)


class GraspPrimitive:
    """Grasp down and flush grasp: open, guarded descent, close, check the fingers."""

    tool = GRIPPER_TOOL

    def __init__(self, name: str) -> None:
        self.name = name

    def grasp_centre(self, proposal, motion: MotionSettings, place: Place) -> tuple[np.ndarray, float, float]:
        """World (x, y) centre, closing angle and opening of the jaws for this proposal."""
        return np.asarray(proposal.position, dtype=float)[:2], float(proposal.angle), self.opening(proposal, motion)

    def opening(self, proposal, motion: MotionSettings) -> float:
        return float(min(proposal.width + motion.grasp_margin, motion.jaw_stroke))

    def _targets(self, proposal, motion: MotionSettings, place: Place) -> tuple[Pose, Pose, Pose, float]:
        xy, angle, opening = self.grasp_centre(proposal, motion, place)
        q = jaw_orientation(angle)
        top = float(proposal.position[2])
        bottom = max(place.floor_z + motion.finger_floor_clearance, top - motion.grasp_depth)
        travel = Pose.from_arrays((xy[0], xy[1], motion.safe_z), q)
        pre = Pose.from_arrays((xy[0], xy[1], top + motion.approach_distance), q)
        goal = Pose.from_arrays((xy[0], xy[1], bottom), q)
        return travel, pre, goal, opening

    def waypoints(self, proposal, motion: MotionSettings, place: Place) -> list[Pose]:
        _, pre, goal, _ = self._targets(proposal, motion, place)
        return [pre, goal]

    def execute(self, cell: Cell, proposal, motion: MotionSettings, place: Place) -> Routine:
        """A routine (yields the actions it starts); returns the Outcome."""
        arm, gripper = cell.arm, cell.gripper
        travel, pre, goal, opening = self._targets(proposal, motion, place)
        yield arm.start_move_to(above(arm.pose().xyz, motion.safe_z))
        yield from use_tool(cell, self.tool, motion)
        yield gripper.start_open(opening)  # type: ignore[union-attr]
        yield arm.start_move_to(travel)
        axis = tuple(float(v) for v in DOWN)
        if not (yield from descend_to(cell, pre, motion)):
            return Outcome(False, BLOCKED, None, axis, opening, aborted=True)  # type: ignore[arg-type]
        result = yield arm.start_guarded_move(goal, motion.approach_speed)
        reading = yield gripper.start_close_jaws()  # type: ignore[union-attr]
        too_wide = reading.width > float(proposal.width) + motion.grasp_width_tolerance
        if reading.object_detected and not too_wide:
            return Outcome(True, "grasped", result.pose, axis, reading.width)  # type: ignore[arg-type]
        yield from stop_holding(cell)
        yield arm.start_move_to(pre)
        # wider than the object the proposal saw: the closing fingers swept a neighbour in
        reason = "wider than proposed" if reading.object_detected else "closed on nothing"
        return Outcome(False, reason, None, axis, reading.width)  # type: ignore[arg-type]


class FlushGraspPrimitive(GraspPrimitive):
    """The jaws close across the nearest wall; the wall-side finger slides down along it.

    The proposal gives where along the wall (and the object's top); across the wall the
    jaws are placed from the bin's geometry, the wall finger's outer face
    `flush_clearance` off the wall, so perception's error near the wall does not matter.
    """

    def grasp_centre(self, proposal, motion: MotionSettings, place: Place) -> tuple[np.ndarray, float, float]:
        xy = np.asarray(proposal.position, dtype=float)[:2].copy()
        opening = motion.jaw_stroke  # fully open: the wall-side finger is then the jaws' outermost part
        # the nearest wall and the direction from it into the bin
        gaps = {(0, +1): xy[0] - place.x[0], (0, -1): place.x[1] - xy[0],
                (1, +1): xy[1] - place.y[0], (1, -1): place.y[1] - xy[1]}
        (axis_i, inward), _ = min(gaps.items(), key=lambda kv: kv[1])
        wall = (place.x if axis_i == 0 else place.y)[0 if inward > 0 else 1]
        # wall-side finger's outer face `flush_clearance` off the wall
        xy[axis_i] = wall + inward * (motion.flush_clearance + motion.finger_thickness + opening / 2)
        angle = 0.0 if axis_i == 0 else math.pi / 2
        return xy, angle, opening


PRIMITIVES: dict[str, SuctionPrimitive | GraspPrimitive] = {
    SUCTION_DOWN: SuctionPrimitive(SUCTION_DOWN),
    SUCTION_SIDE: SuctionPrimitive(SUCTION_SIDE),
    GRASP_DOWN: GraspPrimitive(GRASP_DOWN),
    FLUSH_GRASP: FlushGraspPrimitive(FLUSH_GRASP),
}
