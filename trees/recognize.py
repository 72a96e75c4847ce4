"""Grasp first, then recognize: show the held object to the cameras, match it, weigh it."""
from __future__ import annotations

import numpy as np
from py_trees.common import Status

from perception.recognition import identify
from trees.base import TaskBehaviour
from trees.checks import note_source_reading
from hal.types import Pose
from trees.motion import above, turned_about_z
from trees.perceive import frame_to_view
from trees.tools import carry, gripping


class PresentToCameras(TaskBehaviour):
    """Carry the object to the recognition station and capture its cameras: straight up over
    the source to the station's height first, then across. What hangs below the tool (a
    long object held by one end) then clears the pile before anything moves sideways, and
    what rides on it and is shed as the rise starts and stops falls back into the source;
    carried across at travel height, the held object swept the pile's top over the wall on
    the station's side (fault-mix seed 34646: three objects at once)."""

    WRITES = ("recognition_frames", "tcp_at_capture")

    def step(self):
        cell, motion = self.task.cell, self.task.motion
        arm = cell.arm
        point = np.asarray(cell.recognition.present_point, dtype=float)
        high = max(motion.safe_z, float(point[2]))
        yield from carry(cell, above(arm.pose().xyz, high).xyz, jaws_speed=motion.carry_speed_jaws)
        yield from carry(cell, above(point, high).xyz, jaws_speed=motion.carry_speed_jaws)
        pose = yield from carry(cell, point, jaws_speed=motion.carry_speed_jaws)
        self.bb.recognition_frames = yield from self.capture([cell.camera(n) for n in cell.recognition.cameras])
        self.bb.tcp_at_capture = pose.xyz
        self.feedback_message = f"{len(cell.recognition.cameras)} recognition frames"
        return Status.SUCCESS


class Recognize(TaskBehaviour):
    """Match the held object against the product images; weigh it by the source scale's delta.

    Weight comes from the scale under the source bin: its reading before the pick minus
    its reading now. An ambiguous answer (confidence under `policy.ambiguous_confidence`) is handled as the
    paper's system does: show the object again turned a quarter about the tool axis (up
    to `policy.presentations` views in all, distances merged), then decide by weight alone among
    the best candidates, and else leave it unknown. Only what the cup holds is turned: an
    object in the jaws hangs from a friction grip, often off its centre of mass, and the
    turn swings it out (in 16 runs of 2026-12-24 night, fault mix and the 8-seed stow, 4 of
    28 jaw-held objects shown twice fell after they were recognized, 3 of them out of the
    cell, against 3 of 88, 1 out, shown once; stow seed 505: the toilet brush, held 13 cm
    off centre). A weight under half the lightest
    candidate's is no weight (the object still rests on the source): recognition goes on
    by sight, and the destination's scale weighs it later. SUCCESS with a result even when
    unsure (`name` may be None): the place step decides what an unknown object means.
    """

    READS = ("recognition_frames", "tcp_at_capture", "source_grams_before")
    WRITES = ("recognition",)

    def step(self):
        cell = self.task.cell
        distances: dict[str, float] = {}
        seen = self._look(self.bb.recognition_frames, self.bb.tcp_at_capture, distances)
        measured = now = None
        scale = cell.scale_of(self.source())
        before = self.bb.source_grams_before
        if scale is not None and before is not None:
            now = yield from self.weigh(scale)
            measured = None if now is None else (before - now) / 1000.0
        masses = self.candidate_masses()
        unusable = measured if measured is not None and self._implausible(measured, masses) else None
        if unusable is not None:
            measured = None
        if scale is not None:  # the source without what is held: what the next capture compares with
            note_source_reading(self, now if unusable is None else None)  # (not while it still rests there)
        if not seen and measured is None:
            self.feedback_message = "object not visible and no scale"
            return Status.FAILURE
        allowed = self._candidates()
        temperature = self.task.recognizer.temperature
        result = identify(self._among(distances, allowed), measured, masses, visual_temperature=temperature)
        presentations, method = 1, "images and weight"
        while self._ambiguous(result) and presentations < self.task.policy.presentations and not gripping(cell):
            seen += yield from self._present_again(presentations, distances)
            presentations += 1
            result = identify(self._among(distances, allowed), measured, masses, visual_temperature=temperature)
        if self._ambiguous(result) and measured is not None:
            top = [n for n, _ in result.candidates[:self.task.policy.weight_candidates] if n in masses]
            by_weight = identify({}, measured, {n: masses[n] for n in top})
            if not self._ambiguous(by_weight):
                result, method = by_weight, "weight among candidates"
        if self._ambiguous(result):
            method = "unknown"
        self.bb.recognition = result
        self.task.emit("recognition", name=result.name, confidence=round(float(result.confidence), 4),
                       measured_kg=None if measured is None else round(measured, 4),
                       candidates=[[n, round(float(s), 4)] for n, s in result.candidates[:3]],
                       views_seen=seen, presentations=presentations, method=method,
                       **({} if unusable is None else {"unusable_weight_kg": round(unusable, 4)}))
        weight = "" if measured is None else f", {measured * 1000:.0f} g"
        extra = "" if presentations == 1 else f", {presentations} presentations"
        self.feedback_message = f"{result.name} ({result.confidence:.2f}{weight}{extra}; {method})"
        return Status.SUCCESS

    @staticmethod
    def _implausible(measured_kg: float, masses: dict[str, float]) -> bool:
        """The source lost less than half of what the lightest candidate weighs while the
        tool holds something: the object still rests on the source, or leans across its
        wall, and the weight says nothing of what it is (naming by it picks the lightest
        item)."""
        return bool(masses) and measured_kg < 0.5 * min(masses.values())

    def _candidates(self) -> set[str] | None:
        """What the held object can be: what the state tracker lists where it came from."""
        goal = self.task.goal
        listed = goal.candidates(self.source()) if goal is not None else None
        return None if not listed else set(listed)

    @staticmethod
    def _among(distances: dict[str, float], allowed: set[str] | None) -> dict[str, float]:
        return dict(distances) if allowed is None else {n: d for n, d in distances.items() if n in allowed}

    def _ambiguous(self, result) -> bool:
        return result.name is None or result.confidence < self.task.policy.ambiguous_confidence

    def _look(self, frames, tcp, distances: dict[str, float]) -> int:
        """Merge each frame's visual distances into `distances` (min per item); returns the frames used.
        All the cameras' views of one presentation go to the recognizer together (a
        learned one embeds them in one batch and fuses them)."""
        return self.task.recognizer.view_distances([frame_to_view(f) for f in frames], tcp, distances)

    def _present_again(self, turn: int, distances: dict[str, float]):
        """Turn the object a quarter more about the tool axis and look again (a routine)."""
        cell = self.task.cell
        point = np.asarray(cell.recognition.present_point, dtype=float)
        pose = yield cell.arm.start_move_to(Pose.from_arrays(point, turned_about_z(above(point, point[2]).orientation,
                                                                                   turn * np.pi / 2)))
        frames = yield from self.capture([cell.camera(n) for n in cell.recognition.cameras])
        return self._look(frames, pose.xyz, distances)
