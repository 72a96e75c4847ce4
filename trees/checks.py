"""Checks in transfer: is the object still held, is it one object? (issue: failure recovery)

    still holding?   vacuum or grip lost on the way: the object dropped. The source scale says
                     whether it fell back into the source; either way the tree perceives
                     again next tick, and the state tracker marks the source touched.
    single pick?     the measured weight is well above the recognized item's (the
                     recognizer flags a double pick): put everything back into the source.

Both FAIL the attempt, so the next tick starts over from a fresh capture.
"""
from __future__ import annotations

import numpy as np
from py_trees.common import Status

from trees.base import TaskBehaviour
from trees.motion import above
from trees.place import carry_over, lower_and_release
from trees.tools import holding, stop_holding

BACK_IN_SOURCE_G = 20.0  # the source weighs within this of its reading before the pick
BY_WEIGHT_KG = 0.008  # a dropped object is named by weight only when one candidate is this close


class StillHolding(TaskBehaviour):
    READS = ("source_grams_before",)

    def step(self) -> Status:
        cell = self.task.cell
        if holding(cell):
            return Status.SUCCESS
        stop_holding(cell)
        source = self.source()
        scale, before = cell.scale_of(source), self.read("source_grams_before")
        back, name = None, None
        if scale is not None and before is not None:
            lost_kg = (before - scale.reading().grams) / 1000.0
            back = abs(lost_kg) * 1000.0 <= BACK_IN_SOURCE_G
            if not back:
                name = self._by_weight(lost_kg)
        state = self.task.state
        if state is not None:
            state.touch(source, self.task.clock.now())
            if name is not None and state.where(name) == source:  # it left the source for no location
                state.remove(source, name, self.task.clock.now())
        self.task.emit("dropped", back_in_source=back, name=name)
        where = {True: "it fell back into the source", False: "it is not back in the source",
                 None: "no scale says where"}[back]
        self.feedback_message = f"object dropped in transfer: {where}" + (f" ({name}, by weight)" if name else "")
        return Status.FAILURE

    def _by_weight(self, lost_kg: float) -> str | None:
        """Which item the source is missing, if its weight says so unambiguously: the one
        candidate within `BY_WEIGHT_KG` of what the source lost."""
        goal = self.task.goal
        listed = goal.candidates(self.source()) if goal is not None else None
        near = [n for n, m in self.task.masses.items()
                if (listed is None or n in listed) and abs(m - lost_kg) <= BY_WEIGHT_KG]
        return near[0] if len(near) == 1 else None


class SinglePick(TaskBehaviour):
    """A double pick: the recognizer says so (too heavy for what it looks like), or the
    weight is more than any item the source can hold weighs: put it all back."""

    READS = ("recognition",)
    HEAVIER_THAN_ANY_KG = 0.02  # this much over the heaviest candidate: more than one object

    def step(self) -> Status:
        result = self.read("recognition")
        if result is None or not (result.double_pick or self._heavier_than_any(result)):
            return Status.SUCCESS
        cell, motion = self.task.cell, self.task.motion
        source = cell.locations[self.source()]
        centre = np.asarray(source.center, dtype=float)
        carry_over(cell, centre, motion)
        lower_and_release(cell, centre, motion)
        self.task.emit("put_back", location=source.name, reason="double pick",
                       measured_kg=result.measured_mass, name=result.name)
        self.feedback_message = (f"double pick ({result.measured_mass * 1000:.0f} g for {result.name or 'unknown'}): "
                                 f"put back in {source.name}")
        return Status.FAILURE

    def _heavier_than_any(self, result) -> bool:
        if result.name is not None or result.measured_mass is None:
            return False
        goal = self.task.goal
        listed = goal.candidates(self.source()) if goal is not None else None
        masses = [m for n, m in self.task.masses.items() if listed is None or n in listed]
        return bool(masses) and result.measured_mass > max(masses) + self.HEAVIER_THAN_ANY_KG
