"""Checks that end a task: the source is empty, the goal says it is done (the budget: trees/wind_down.py)."""
from __future__ import annotations

from py_trees.common import Status

from trees.base import TaskBehaviour


class SourceEmpty(TaskBehaviour):
    """SUCCESS once perception has found the source bin empty. Where its scale or the
    tracker still says something is there (a clear glass, a flat pack the depth misses),
    the message says so: the task ends with what the cameras cannot see named, not with
    the source called empty."""

    READS = ("source_empty", "source_grams_before")

    def step(self) -> Status:
        if self.read("source_empty", False):
            self.feedback_message = "source is empty" + self._unseen()
            return Status.SUCCESS
        return Status.FAILURE

    def _unseen(self) -> str:
        grams, state = self.read("source_grams_before", None), self.task.state
        listed = len(state.contents.get(self.source(), [])) if state is not None else 0
        heavy = grams is not None and grams > self.task.policy.back_in_source_g
        said = []
        if heavy:
            said.append(f"its scale reads {grams:.0f} g")
        if listed:
            said.append(f"the tracker lists {listed} there")
        return " to the cameras, but " + " and ".join(said) if said else ""


class GoalReached(TaskBehaviour):
    """SUCCESS once the task's goal says it is finished (a pick order fulfilled)."""

    def step(self) -> Status:
        why = self.task.goal.finished() if self.task.goal is not None else None
        if why:
            self.feedback_message = why
            return Status.SUCCESS
        return Status.FAILURE
