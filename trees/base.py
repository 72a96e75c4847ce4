"""The one base class of pickfirst's behaviours.

A behaviour declares the blackboard keys it reads and writes (in the `/task`
namespace), receives the `TaskContext` in `setup(task=...)`, and implements `step()`.
A HAL error during `step()` is a FAILURE with the error as feedback, an event in the
trace, and a `fault` record on the blackboard for the recovery subtrees
(`trees/recovery.py`): the tree decides what to do about it, the behaviour never
swallows it silently.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import py_trees
from py_trees.common import Access, Status

from hal.errors import HalError
from trees.context import TaskContext

NAMESPACE = "/task"


@dataclass(frozen=True)
class DeviceFaultRecord:
    """A device error a behaviour met, for the recovery subtrees to handle."""

    device: str
    operation: str
    error: str  # the HalError class name
    detail: str
    node: str  # the behaviour that met it


def clear_task_blackboard() -> None:
    """Forget every key of the task namespace: a new task must not see the last one's
    values (py_trees' blackboard is process-wide storage)."""
    storage = py_trees.blackboard.Blackboard.storage
    for key in [k for k in storage if k.startswith(NAMESPACE + "/")]:
        py_trees.blackboard.Blackboard.unset(key)


class TaskBehaviour(py_trees.behaviour.Behaviour):
    READS: ClassVar[tuple[str, ...]] = ()
    WRITES: ClassVar[tuple[str, ...]] = ()

    def __init__(self, name: str | None = None) -> None:
        super().__init__(name or self.__class__.__name__)
        self.bb = self.attach_blackboard_client(name=self.name, namespace=NAMESPACE)
        for key in self.READS:
            self.bb.register_key(key=key, access=Access.READ)
        for key in self.WRITES:
            self.bb.register_key(key=key, access=Access.WRITE)
        if "fault" not in self.WRITES:
            self.bb.register_key(key="fault", access=Access.WRITE)
        if "source" not in self.WRITES and "source" not in self.READS:
            self.bb.register_key(key="source", access=Access.READ)
        self.task: TaskContext | None = None

    def setup(self, **kwargs) -> None:
        task = kwargs.get("task")
        if not isinstance(task, TaskContext):
            raise TypeError(f"{self.name}: setup needs task=TaskContext(...), got {type(task).__name__}")
        self.task = task

    def update(self) -> Status:
        assert self.task is not None, f"{self.name}: setup() was not called"
        self.feedback_message = ""  # never show last tick's message as this tick's
        try:
            return self.step()
        except HalError as exc:
            self.feedback_message = f"device error: {exc}"
            self.bb.fault = DeviceFaultRecord(exc.device, exc.operation, type(exc).__name__, exc.detail, self.name)
            self.task.emit("fault", node=self.name, device=exc.device, operation=exc.operation,
                           error=type(exc).__name__, detail=exc.detail)
            return Status.FAILURE

    def step(self) -> Status:
        raise NotImplementedError

    def source(self) -> str:
        """The location this attempt picks from (`choose source` sets it; the cell's source by default)."""
        return self.read("source") or self.task.cell.source()

    def candidate_masses(self) -> dict[str, float]:
        """Catalog masses (kg) of the items the source may hold: what the goal lists there,
        or every catalog item when it lists nothing (unknowns, no goal)."""
        goal = self.task.goal
        listed = goal.candidates(self.source()) if goal is not None else None
        if not listed:
            return dict(self.task.masses)
        return {n: m for n, m in self.task.masses.items() if n in listed}

    def weigh(self, scale) -> float:
        """Grams on `scale` once it settles (within `MotionSettings.scale_timeout_s`); when it
        never settles, the last reading, and the trace says so (a `scale_unsettled` event)."""
        r = scale.stable_reading(self.task.motion.scale_timeout_s)
        if not r.stable:
            self.task.emit("scale_unsettled", node=self.name, scale=scale.name, grams=round(float(r.grams), 1),
                           waited_s=self.task.motion.scale_timeout_s)
        return float(r.grams)

    def read(self, key: str, default=None):
        """A blackboard value of this behaviour's namespace, or `default` if unset."""
        try:
            return self.bb.get(key)
        except KeyError:
            return default
