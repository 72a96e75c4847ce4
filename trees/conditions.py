"""Checks that end a task: the source is empty, the goal says it is done, the time budget is spent."""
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


class BudgetSpent(TaskBehaviour):
    """SUCCESS once the task's time budget (on the task clock) is used up."""

    def step(self) -> Status:
        elapsed = self.task.elapsed()
        if elapsed >= self.task.budget_s:
            self.feedback_message = f"budget spent ({elapsed:.0f} s of {self.task.budget_s:.0f} s)"
            return Status.SUCCESS
        self.feedback_message = f"{self.task.budget_s - elapsed:.0f} s left"
        return Status.FAILURE
