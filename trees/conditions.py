"""Checks that end a task: the source is empty, the goal says it is done (the budget: trees/wind_down.py)."""
from __future__ import annotations

from py_trees.common import Status

from trees.base import TaskBehaviour
from trees.checks import still_in_source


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
        said = still_in_source(self, self.read("source_grams_before", None))
        return " to the cameras, but " + " and ".join(said) if said else ""


class GoalReached(TaskBehaviour):
    """SUCCESS once the task's goal says it is finished (a pick order fulfilled)."""

    def step(self) -> Status:
        why = self.task.goal.finished() if self.task.goal is not None else None
        if why:
            self.feedback_message = why
            return Status.SUCCESS
        return Status.FAILURE
