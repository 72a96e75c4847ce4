"""Which tool holds the object, and how to ask it: one place for tool-specific checks.

The helpers that act are routines (generators yielding HAL actions): a behaviour's
`step()` runs them with `yield from` (trees/base.py).

The ARC cell's end-effector carries a suction cup and parallel jaws. The tree speaks of
tools by what they carry: "suction" (the cell's suction cup) and "gripper" (its jaws). The
arm's tool for each is the one the deployment declares carrying that device
(`[tools.NAME] device = ...`), or, with no tools declared, the arm's tool of that name
(the sim's "suction" and "gripper"); a single-tool arm ("tool0") is a suction arm. The
active tool (`Arm.tool`) says which one holds what was picked.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from hal.actions import Routine
from hal.cell import Cell
from hal.types import Pose
from trees.motion import above, tool_axis

SUCTION_TOOL = "suction"
GRIPPER_TOOL = "gripper"


def tool_for(cell: Cell, role: str) -> str | None:
    """The arm's tool that carries the cell's `role` device ("suction" or "gripper"), if any."""
    device = cell.gripper if role == GRIPPER_TOOL else cell.suction
    arm = cell.arm
    if device is not None:
        for name in arm.tools():
            if arm.tool_spec(name).device == device.name:
                return name
    return role if role in arm.tools() else None


def can_grasp(cell: Cell) -> bool:
    """The cell has parallel jaws and an arm that can make them its tool."""
    return cell.gripper is not None and tool_for(cell, GRIPPER_TOOL) is not None


def use_tool(cell: Cell, role: str, motion=None) -> Routine:
    """Make the tool for `role` the arm's tool, if the arm has one (else leave it be). A
    tool declared with `change_at` is changed there (a tool stand, a spot clear of the
    bins to flip the cup): up to travel height, over, down to it, change."""
    name = tool_for(cell, role)
    arm = cell.arm
    if name is None or arm.tool == name:
        return
    spot = arm.tool_spec(name).change_at
    if spot is not None and motion is not None:
        yield arm.start_move_to(above(arm.pose().xyz, motion.safe_z))
        yield arm.start_move_to(above(np.asarray(spot, dtype=float), motion.safe_z))
        yield arm.start_move_to(Pose(tuple(float(v) for v in spot), arm.pose().orientation))
    yield arm.start_set_tool(name)


def gripping(cell: Cell) -> bool:
    """True when the jaws, not the suction cup, are the tool in use."""
    return cell.gripper is not None and cell.arm.tool == tool_for(cell, GRIPPER_TOOL)


def carry(cell: Cell, target_xyz, speed: float | None = None, jaws_speed: float | None = None) -> Routine:
    """Move the held object to `target_xyz` pointing down: the cup at the arm's speed; the
    jaws keep their angle about z (turning would swing the object about the fingers) at
    `jaws_speed` (a friction grip is carried more gently than a sealed cup). Returns the
    pose reached."""
    arm = cell.arm
    if gripping(cell):
        return (yield arm.start_move_to(Pose.from_arrays(target_xyz, arm.pose().orientation), jaws_speed))
    return (yield arm.start_move_to(above(target_xyz, float(target_xyz[2])), speed))


def holding(cell: Cell) -> bool:
    """Does the active tool still hold something (seal flag, or fingers stopped on an object)?"""
    if gripping(cell):
        return cell.gripper.reading().object_detected  # type: ignore[union-attr]
    return cell.suction.reading().sealed


def let_go(cell: Cell) -> Routine:
    """Release whatever the active tool holds: vacuum off and blow off, or open the jaws."""
    if gripping(cell):
        yield cell.gripper.start_open()  # type: ignore[union-attr]
    else:
        yield cell.suction.start_release()
    cell.arm.hold(None)


def stop_holding(cell: Cell) -> Routine:
    """After a failed pick: vacuum off / jaws open, so the next try starts clean."""
    if gripping(cell):
        yield cell.gripper.start_open()  # type: ignore[union-attr]
    else:
        yield cell.suction.start_off()
    cell.arm.hold(None)


def over_location(cell: Cell, xy) -> str | None:
    """The location whose opening is under the point `xy`, or None (over the floor)."""
    return next((name for name, loc in cell.locations.items() if loc.covers(xy)), None)


def let_go_over_a_location(cell: Cell, source: str, motion) -> Routine:
    """`stop_holding`, but jaws open only over a location: fingers whose gap fell under the
    gripper's detection threshold may still pinch something thin (a pair of gloves by an
    edge, 1.4 mm apart), and opened at the recognition station it fell out of the cell.
    Elsewhere the jaws are carried back over `source` and lowered into it first."""
    if gripping(cell) and over_location(cell, cell.arm.pose().xyz) is None:
        yield from put_back(cell, source, motion)
    else:
        yield from stop_holding(cell)


def back_out(cell: Cell, motion) -> Routine:
    """From wherever the tool stopped (in the clutter, after a fault or a stop), back it
    out along its own axis, as the lift does: up to `motion.approach_distance` at the
    approach speed, keeping its angle. A fast start drags what lies on or beside the held
    object (or the tool) along, over a low wall: a fault recovery that rose at full speed
    from a pick flung a wine glass out of the tote. Nothing to do at travel height."""
    arm = cell.arm
    pose = arm.pose()
    axis = tool_axis(pose.orientation)
    rise = -axis[2]  # metres gained per metre backed out
    if rise <= 1e-6:
        return
    distance = min(motion.approach_distance, (motion.safe_z - pose.xyz[2]) / rise)
    if distance > 1e-3:
        yield arm.start_move_to(Pose.from_arrays(pose.xyz - distance * axis, pose.orientation),
                                motion.approach_speed)


def rise_to_travel_height(cell: Cell, motion) -> Routine:
    """`back_out`, then straight up to travel height: the cup turned to point down, the
    jaws keeping their angle (as `carry` moves them)."""
    yield from back_out(cell, motion)
    yield from carry(cell, above(cell.arm.pose().xyz, motion.safe_z).xyz, jaws_speed=motion.carry_speed_jaws)


def carry_over(cell: Cell, spot: np.ndarray, motion) -> Routine:
    """Up to travel height (out of the clutter slowly) and over `spot`, holding the object
    as the tool needs. From higher up (the recognition station) it stays at that height:
    what hangs from the tool goes over the piles, not through them, and the guarded
    descent that follows (`lower_and_release`) stops where it first touches (a table cloth
    held by one end hangs 26 cm below the cup; carried from the station at travel height
    it caught on the tote's pile and was pulled off the cup)."""
    height = float(cell.arm.pose().xyz[2])
    if height <= motion.safe_z:
        yield from rise_to_travel_height(cell, motion)
        height = motion.safe_z
    yield from carry(cell, above(spot, height).xyz, jaws_speed=motion.carry_speed_jaws)


def put_back(cell: Cell, location: str, motion) -> Routine:
    """Carry what the tool holds over the middle of `location`, lower it until it touches
    and let go (a double pick, a fault, the end of a task)."""
    centre = np.asarray(cell.locations[location].center, dtype=float)
    yield from carry_over(cell, centre, motion)
    yield from lower_and_release(cell, centre, motion)


def lower_and_release(cell: Cell, spot: np.ndarray, motion, released: Callable[[], None] | None = None) -> Routine:
    """Guarded descent until the held object (or the tool) touches, release, back up;
    returns the guarded move's result. `released()` is called the moment the tool has
    let go (the state tracker is told then, before the tool goes back up).

    Never let go from travel height: a dropped object can bounce out of its bin.
    """
    arm = cell.arm
    down = yield arm.start_guarded_move(Pose.from_arrays(np.asarray(spot, float) + np.array([0, 0, 0.005]),
                                                         arm.pose().orientation), motion.place_speed)
    yield from let_go(cell)
    if released is not None:
        released()
    yield arm.start_move_to(above(down.pose.xyz, motion.safe_z))
    return down
