"""Choose a proposal and pick with suction: guarded approach, vacuum, check, lift."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from py_trees.common import Status

from hal.errors import SafetyViolation
from hal.types import Pose
from perception.types import SuctionProposal
from trees.base import TaskBehaviour
from trees.motion import above, pose_along


@dataclass(frozen=True)
class Pick:
    """A held object: how it was picked and where the tool is."""

    proposal: SuctionProposal
    axis: tuple[float, float, float]  # approach direction
    contact: Pose  # tool pose at contact


def approach_axis(proposal: SuctionProposal) -> np.ndarray:
    """Against the surface normal: from above for suction down (normal within 40 degrees
    of up), from the side for suction side, so the cup meets the surface square on."""
    n = np.asarray(proposal.normal, dtype=float)
    return -n / np.linalg.norm(n)


def overshoot_above_floor(target: np.ndarray, axis: np.ndarray, overshoot: float, floor_z: float,
                          clearance: float = 0.002) -> float:
    """How far past the surface a guarded approach may aim without aiming into the bin floor."""
    down = -float(axis[2])
    if down <= 1e-6:
        return overshoot
    room = (float(target[2]) - floor_z - clearance) / down
    return float(np.clip(room, 0.0, overshoot))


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


class SuctionPick(TaskBehaviour):
    """Try each alternative: approach, guarded move to contact, vacuum on, check the seal.

    A failed alternative goes back to the planner (it suppresses that spot) and the next
    is tried at once, as the paper's speed picking does with immediate vacuum feedback.
    The guarded move aims `approach_overshoot` past the surface, but never into the bin
    floor. An alternative whose approach the safety envelope would refuse is rejected
    without moving: the planner suppresses it, but it is no attempt of its primitive.
    """

    READS = ("decision",)
    WRITES = ("pick",)

    def step(self) -> Status:
        arm, suction, motion = self.task.cell.arm, self.task.cell.suction, self.task.motion
        reasons = []
        floor_z = self.task.cell.locations[self.task.cell.source()].center[2]
        for proposal in self.bb.decision.alternatives:
            axis = approach_axis(proposal)
            target = np.asarray(proposal.position, dtype=float)
            pre = pose_along(target, axis, motion.approach_distance)
            goal = pose_along(target, axis, -overshoot_above_floor(target, axis, motion.approach_overshoot, floor_z))
            try:
                arm.safety.check_move(arm.name, "guarded_move", pre, motion.approach_speed)
                arm.safety.check_move(arm.name, "guarded_move", goal, motion.approach_speed)
            except SafetyViolation as exc:
                self.task.planner.reject(proposal, f"unsafe: {exc.detail}")
                self.task.emit("rejected", primitive=proposal.primitive, reason=exc.detail,
                               position=[round(float(v), 4) for v in proposal.position])
                reasons.append(f"{proposal.primitive} refused: {exc.detail}")
                continue
            arm.move_to(above(arm.pose().xyz, motion.safe_z))
            arm.move_to(above(pre.xyz, motion.safe_z, axis))
            arm.move_to(pre)
            result = arm.guarded_move(goal, motion.approach_speed)
            if not result.hit:
                reasons.append(self._attempt(proposal, False, "no contact", 0.0))
                arm.move_to(pre)
                continue
            reading = suction.on()
            if reading.sealed:
                self.bb.pick = Pick(proposal, tuple(float(v) for v in axis), result.pose)
                self.feedback_message = self._attempt(proposal, True, "sealed", reading.vacuum_kpa)
                return Status.SUCCESS
            suction.off()
            reasons.append(self._attempt(proposal, False, "no seal", reading.vacuum_kpa))
            arm.move_to(pre)
        self.feedback_message = "; ".join(reasons) or "no alternatives"
        return Status.FAILURE

    def _attempt(self, proposal: SuctionProposal, success: bool, reason: str, vacuum_kpa: float) -> str:
        """Tell the planner and the trace how one alternative went; returns a feedback line."""
        self.task.planner.record(proposal, success, reason)
        self.task.emit("attempt", primitive=proposal.primitive, success=success, reason=reason,
                       score=round(float(proposal.score), 4), vacuum_kpa=round(float(vacuum_kpa), 2),
                       position=[round(float(v), 4) for v in proposal.position])
        return f"{proposal.primitive} {reason} ({vacuum_kpa:.0f} kPa)"


class Lift(TaskBehaviour):
    """Back out along the approach axis and up to travel height; the seal must hold."""

    READS = ("pick",)

    def step(self) -> Status:
        arm, suction, motion = self.task.cell.arm, self.task.cell.suction, self.task.motion
        pick: Pick = self.bb.pick
        back = pose_along(pick.contact.xyz, np.asarray(pick.axis), motion.approach_distance)
        arm.move_to(back)
        arm.move_to(above(back.xyz, motion.safe_z))
        reading = suction.reading()
        if not reading.sealed:
            suction.off()
            self.feedback_message = "object lost during lift"
            return Status.FAILURE
        self.feedback_message = f"lifted, vacuum {reading.vacuum_kpa:.0f} kPa"
        return Status.SUCCESS
