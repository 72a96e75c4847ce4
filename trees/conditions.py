"""Checks that end a task: the source is empty, the goal says it is done (the budget: trees/wind_down.py)."""
from __future__ import annotations

from py_trees.common import Status

from trees.base import TaskBehaviour
from trees.checks import account_listed_but_gone, still_in_source


class SourceEmpty(TaskBehaviour):
    """SUCCESS once perception has found the source bin empty. Where its scale or the
    tracker still says something is there (a clear glass, a flat pack the depth misses),
    the message says so: the task ends with what the cameras cannot see named, not with
    the source called empty. Where the scale agrees with the cameras (it reads no more
    than `policy.back_in_source_g`), what the tracker still lists there that the scale
    would feel is not there and leaves it (`trees.checks.account_listed_but_gone`; that
    takes a few scale readings, ticks in which this check is RUNNING)."""

    READS = ("source_empty", "source_grams_before")

    def step(self):
        if not self.read("source_empty", False):
            return Status.FAILURE
        grams = self.read("source_grams_before", None)
        if grams is not None and grams <= self.task.policy.back_in_source_g:
            yield from account_listed_but_gone(self, grams)
        self.feedback_message = "source is empty" + self._unseen()
        return Status.SUCCESS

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
