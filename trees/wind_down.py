"""Ending a task safely: the budget spent, the attempts used, or an operator stop.

    wind down (sequence, memory)
    ├── time to stop?          (selector: budget spent?, attempts used?, stop requested?)
    └── put down what is held  (back where it came from, then home)

The task trees tick this branch before the attempt on every tick, so it preempts a
running attempt: py_trees halts the attempt (its running action stops where it is,
what is held stays held: trees/base.py), and the put-down carries the object back over
the source, lowers it until it touches and lets go. It never preempts a critical
stretch (`TaskContext.critical`: an object let go but not yet tracked); it waits for
its end. The reason it ends for is `TaskContext.ending`.
"""
from __future__ import annotations

import py_trees
from py_trees.common import Status

from hal.errors import HalError
from trees.base import TaskBehaviour
from trees.checks import put_back_and_check
from trees.tools import gripping, holding, let_go_over_a_location, rise_to_travel_height


class _StopCondition(TaskBehaviour):
    """SUCCESS (and `task.ending` set) when the task must end, unless a critical stretch runs."""

    def step(self) -> Status:
        why = self.reason()
        if not why:
            return Status.FAILURE
        if self.task.in_critical:
            self.feedback_message = f"{why}: waiting for the tracker"
            return Status.FAILURE
        self.feedback_message = why
        if self.task.ending is None:
            self.task.ending = why
        return Status.SUCCESS

    def reason(self) -> str:
        raise NotImplementedError


class BudgetUsedUp(_StopCondition):
    """The time budget (on the task clock) is used up."""

    def reason(self) -> str:
        elapsed = self.task.elapsed()
        if elapsed >= self.task.budget_s:
            return f"budget spent ({elapsed:.0f} s of {self.task.budget_s:.0f} s)"
        return ""


class AttemptsUsed(_StopCondition):
    """`max_attempts` pick attempts have been made."""

    def reason(self) -> str:
        limit = self.task.max_attempts
        if limit is not None and self.task.attempts >= limit:
            return f"{self.task.attempts} attempts (run.max_attempts)"
        return ""


class StopRequested(_StopCondition):
    """The operator asked for a graceful stop (Ctrl-C, SIGTERM, `pickfirst control stop`)."""

    def reason(self) -> str:
        return f"operator stop ({self.task.stop_requested})" if self.task.stop_requested else ""


class PutDownHeld(TaskBehaviour):
    """Whatever the tool holds goes back into the source it came from; the tool is left
    empty (vacuum off, jaws open) and the arm home."""

    READS = ("source_grams_before",)

    def step(self):
        """SUCCESS in any case: the task ends. A device that fails here (the arm that faulted
        is why the budget ran out) leaves things as they are, and the trace says so; so does
        a latched protective stop (nothing moves until a person has looked)."""
        if self.task.latched:
            self.feedback_message = f"latched ({self.task.latched}): nothing moved, what is held stays held"
            self.task.emit("held_after_latch", reason=self.task.latched)
            return Status.SUCCESS
        try:
            return (yield from self._put_down())
        except HalError as exc:
            self.task.emit("fault", node=self.name, device=exc.device, operation=exc.operation,
                           error=type(exc).__name__, detail=exc.detail)
            self.feedback_message = f"could not put down what is held: {exc}"
            return Status.SUCCESS

    def _put_down(self):
        cell, motion = self.task.cell, self.task.motion
        source = self.source()
        held = holding(cell)
        if held:
            reason = self.task.ending or "wind down"
            yield from put_back_and_check(self, reason, f"when put back ({reason})")
        elif gripping(cell) or cell.suction.reading().on:
            yield from let_go_over_a_location(cell, source, motion)
        yield from rise_to_travel_height(cell, motion)
        yield cell.arm.start_home()
        self.feedback_message = f"put back into {source}, arm home" if held else "nothing held, arm home"
        return Status.SUCCESS


def create_wind_down() -> py_trees.behaviour.Behaviour:
    stop = py_trees.composites.Selector("time to stop?", memory=False, children=[
        BudgetUsedUp("budget spent?"),
        AttemptsUsed("attempts used?"),
        StopRequested("stop requested?"),
    ])
    return py_trees.composites.Sequence("wind down", memory=True, children=[stop, PutDownHeld("put down what is held")])


__all__ = ["BudgetUsedUp", "AttemptsUsed", "StopRequested", "PutDownHeld", "create_wind_down"]
