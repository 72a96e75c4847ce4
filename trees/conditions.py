"""Checks that end a task: the source is empty, the goal says it is done (the budget: trees/wind_down.py)."""
from __future__ import annotations

from py_trees.common import Status

from trees.base import TaskBehaviour


class SourceEmpty(TaskBehaviour):
    """SUCCESS once perception has found the source bin empty."""

    READS = ("source_empty",)

    def step(self) -> Status:
        if self.read("source_empty", False):
            self.feedback_message = "source is empty"
            return Status.SUCCESS
        return Status.FAILURE


class GoalReached(TaskBehaviour):
    """SUCCESS once the task's goal says it is finished (a pick order fulfilled)."""

    def step(self) -> Status:
        why = self.task.goal.finished() if self.task.goal is not None else None
        if why:
            self.feedback_message = why
            return Status.SUCCESS
        return Status.FAILURE
