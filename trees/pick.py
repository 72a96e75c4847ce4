"""Choose proposals and pick: the planner's alternatives, tried with their primitives, then lift."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from py_trees.common import Status

from hal.errors import SafetyViolation
from hal.types import Pose
from perception.surface_colour import patch_colour
from trees.base import TaskBehaviour
from trees.checks import check_source_after_release
from trees.motion import above, pose_along
from trees.primitives import LEAK, PRIMITIVES, Outcome, Place, overshoot_above_floor, suction_axis
from trees.tools import GRIPPER_TOOL, holding, lower_and_release, stop_holding, tool_for

__all__ = ["Pick", "SelectProposal", "PickWithPrimitives", "lift", "approach_axis", "overshoot_above_floor"]


@dataclass(frozen=True)
class Pick:
    """A held object: how it was picked and where the tool is."""

    proposal: Any  # SuctionProposal or GraspProposal
    axis: tuple[float, float, float]  # approach direction
    contact: Pose  # tool pose at contact
    tool: str = "suction"


def approach_axis(proposal, motion=None) -> np.ndarray:
    """The direction a suction proposal is approached from (trees.primitives.suction_axis)."""
    from trees.context import MotionSettings
    return suction_axis(proposal, motion or MotionSettings())


class SelectProposal(TaskBehaviour):
    """Ask the planner for a short list of alternatives to try in quick succession."""

    READS = ("proposals",)
    WRITES = ("decision",)

    def step(self) -> Status:
        decision = self.task.planner.decide(self.bb.proposals)
        self.bb.decision = decision
        self.task.emit("decision", considered=decision.considered, suppressed=decision.suppressed,
                       gammas=decision.gammas, alternatives=decision.explanation)
        if decision.empty:
            self.feedback_message = f"nothing to try ({decision.suppressed} of {decision.considered} suppressed)"
            return Status.FAILURE
        best = decision.alternatives[0]
        self.feedback_message = f"{len(decision.alternatives)} alternatives, best {best.primitive} {best.score:.2f}"
        return Status.SUCCESS


class PickWithPrimitives(TaskBehaviour):
    """Try each alternative with its primitive (trees/primitives.py) until one holds.

    An attempt succeeds when the object is still held after the lift to travel height
    (a grasp that slips out on the way up is a failed grasp, as the paper counts it).
    A failed alternative goes back to the planner (it suppresses that spot) and the next
    is tried at once, as the paper's speed picking does with immediate feedback from the
    vacuum or the finger gap. An alternative whose approach the safety envelope would
    refuse is rejected without moving, and one whose guarded descent to the
    pre-approach pose meets something is abandoned there: the planner suppresses both,
    but neither is an attempt of its primitive (the trace has them as `rejected`).
    The batch rests on one capture, so what a failed attempt may have moved is not
    tried on it: after an object was lifted and came back down (slipped, put back) the
    batch ends, and after a failed grasp the alternatives within `disturbance_radius`
    of it wait for the next capture (the fingers push what they land on or sweep).
    """

    READS = ("decision", "source_grams_before", "frames")
    WRITES = ("pick",)

    def step(self) -> Status:
        cell, motion = self.task.cell, self.task.motion_settings()
        place = Place.of(cell, self.source())
        reasons = []
        disturbed: list[np.ndarray] = []  # where failed grasps may have pushed things since the capture
        for proposal in self.bb.decision.alternatives:
            if reasons and self.task.planner.suppressed(proposal):
                continue  # what just failed rules this one out too (a leak nearby)
            if self._near(proposal, disturbed):
                reasons.append(f"{proposal.primitive} left for a new capture (a failed grasp nearby)")
                continue
            primitive = PRIMITIVES[proposal.primitive]
            refused = self._refused(primitive, proposal, place)
            if refused:
                reasons.append(refused)
                continue
            outcome = yield from primitive.execute(cell, proposal, motion, place)
            if outcome.aborted:  # blocked on the way down: no attempt, but the primitive failed to get there
                self.task.planner.reject(proposal, outcome.reason, blocked=True)
                self.task.emit("rejected", primitive=proposal.primitive, reason=outcome.reason,
                               position=[round(float(v), 4) for v in proposal.position])
                reasons.append(f"{proposal.primitive} {outcome.reason}")
                continue
            pick = None
            if outcome.success:
                pick = Pick(proposal, outcome.axis, outcome.contact, primitive.tool)  # type: ignore[arg-type]
                if not (yield from lift(cell, pick, motion)):
                    outcome = Outcome(False, "lost during lift", None, outcome.axis, outcome.reading)
                    yield from check_source_after_release(self, where="during the lift")
                elif (yield from self._two_or_more()):  # weighed before leaving the bin: back in at once
                    yield from lower_and_release(cell, np.asarray(pick.contact.xyz, dtype=float), motion)
                    outcome = Outcome(False, "double pick", None, outcome.axis, outcome.reading)
                    yield from check_source_after_release(self, where="when a double pick was let go")
                else:  # out of the clutter: from here on the safety layer keeps what is held clear too
                    cell.arm.hold(held_extent(outcome, place, motion))
            if outcome.reason == LEAK:
                self._remember_leak(proposal)
            line = self._attempt(proposal, outcome)
            if outcome.success:
                self.bb.pick = pick
                self.feedback_message = line
                return Status.SUCCESS
            reasons.append(line)
            if pick is not None:  # something was lifted and came back down: the capture is out of date
                break
            if primitive.tool == GRIPPER_TOOL:  # closing fingers push what they touch
                disturbed.append(np.asarray(proposal.position, dtype=float)[:2])
        self.feedback_message = "; ".join(reasons) or "no alternatives"
        return Status.FAILURE

    def _remember_leak(self, proposal) -> None:
        """Tell the planner the colour of the surface that leaked (from the view the spot is in)."""
        frames = self.read("frames")
        view = getattr(proposal, "view", -1)
        if frames and 0 <= view < len(frames):
            self.task.planner.note_leak(patch_colour(frames[view].color, proposal.pixel))

    def _near(self, proposal, disturbed: list[np.ndarray]) -> bool:
        """Within reach of a failed grasp of this batch (its fingers may have moved things there)."""
        xy = np.asarray(proposal.position, dtype=float)[:2]
        radius = self.task.motion.disturbance_radius
        return any(float(np.linalg.norm(xy - d)) < radius for d in disturbed)

    def _two_or_more(self):
        """The source scale lost more than any one item it holds weighs (a routine)."""
        scale, before = self.task.cell.scale_of(self.source()), self.read("source_grams_before")
        if scale is None or before is None:
            return False
        masses = self.candidate_masses().values()
        now = yield from self.weigh(scale)
        if now is None:
            return False
        lost_kg = (before - now) / 1000.0
        return bool(masses) and lost_kg > max(masses) + self.task.policy.heavier_than_any_kg

    def _refused(self, primitive, proposal, place: Place) -> str:
        """Why the safety envelope refuses this alternative's approach ("" if it does not)."""
        arm, motion = self.task.cell.arm, self.task.motion_settings()
        try:
            arm.check_path(primitive.waypoints(proposal, motion, place), motion.approach_speed, "guarded_move",
                           from_here=False, tool=tool_for(self.task.cell, primitive.tool))
        except SafetyViolation as exc:
            self.task.planner.reject(proposal, f"unsafe: {exc.detail}")
            self.task.emit("rejected", primitive=proposal.primitive, reason=exc.detail,
                           position=[round(float(v), 4) for v in proposal.position])
            return f"{proposal.primitive} refused: {exc.detail}"
        if proposal.primitive not in ("suction-down", "suction-side") and self.task.cell.gripper is None:
            self.task.planner.reject(proposal, "no gripper in this cell")
            return f"{proposal.primitive} refused: no gripper"
        return ""

    def _attempt(self, proposal, outcome: Outcome) -> str:
        """Tell the planner and the trace how one alternative went; returns a feedback line."""
        self.task.planner.record(proposal, outcome.success, outcome.reason)
        self.task.attempts += 1
        jaws = proposal.primitive in ("grasp-down", "flush-grasp")
        extra = ({"width_m": round(float(outcome.reading), 4)} if jaws
                 else {"vacuum_kpa": round(float(outcome.reading), 2)})
        self.task.emit("attempt", primitive=proposal.primitive, success=outcome.success, reason=outcome.reason,
                       score=round(float(proposal.score), 4),
                       position=[round(float(v), 4) for v in proposal.position], **extra)
        shown = f"{outcome.reading * 1000:.0f} mm" if jaws else f"{outcome.reading:.0f} kPa"
        return f"{proposal.primitive} {outcome.reason} ({shown})"


def held_extent(outcome: Outcome, place: Place, motion) -> tuple[float, float, float]:
    """The box the safety layer keeps clear for what was just picked and lifted, before
    anyone knows what it is: the footprint setting across the tool axis; along it, for a
    pick from above, down to the bin floor from where the tool met it (the most it can
    hang down), else the footprint too. (Set once the lift is done: in the clutter the
    object is where it was, and the guess would put it through the floor it stood on.)"""
    f = motion.held_footprint
    if outcome.contact is not None and outcome.axis[2] < -0.9:
        return f, f, float(np.clip(outcome.contact.xyz[2] - place.floor_z, 0.01, 0.3))
    return f, f, f


def lift(cell, pick: Pick, motion):
    """Back out along the approach axis and up to travel height; True if the tool still holds (a routine).

    The jaws keep their angle and go straight up; the cup backs out against its approach.
    A lost object leaves the tool released (vacuum off, jaws open).
    """
    arm = cell.arm
    back = pose_along(pick.contact.xyz, np.asarray(pick.axis), motion.approach_distance)
    # out of the clutter slowly (neighbours drag on the object), then at travel speed
    if pick.tool == GRIPPER_TOOL:
        yield arm.start_move_to(Pose(back.position, pick.contact.orientation), motion.approach_speed)
        yield arm.start_move_to(Pose.from_arrays((back.xyz[0], back.xyz[1], motion.safe_z), pick.contact.orientation))
    else:
        yield arm.start_move_to(back, motion.approach_speed)
        yield arm.start_move_to(above(back.xyz, motion.safe_z))
    if holding(cell):
        return True
    yield from stop_holding(cell)
    return False
