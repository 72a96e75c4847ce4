"""The one base class of pickfirst's behaviours.

A behaviour declares the blackboard keys it reads and writes (in the `/task`
namespace), receives the `TaskContext` in `setup(task=...)`, and implements `step()`.
A HAL error during `step()` is a FAILURE with the error as feedback, an event in the
trace, and a `fault` record on the blackboard for the recovery subtrees
(`trees/recovery.py`): the tree decides what to do about it, the behaviour never
swallows it silently. A motion the safety layer refuses (`SafetyViolation`) is a FAILURE
too, with a `refused` event and a `refusal` record: not a fault (no device is
reconnected); the tree only puts down what the tool holds.

`step()` either returns a status at once (a check, a computation) or is a generator
that yields the HAL actions it starts (`hal/actions.py`) and returns a status:

    def step(self):
        pose = yield self.task.cell.arm.start_move_to(target)   # RUNNING until it is done
        return Status.SUCCESS

Each tick polls the running action and returns RUNNING while it runs; when it is done,
the generator gets its value (or its HalError, raised at the `yield`) and runs on to
its next action, polled at once while the tick has time left, or to its end. On the
simulated clock a tick lets the actions go up to the tick's end (`TaskContext.tick_deadline`),
so motions follow each other without idle time between them; on a wall clock each
running action gets one slice per tick. A tick's bound: one tick period of device time,
plus the computation between yields. When a running behaviour is halted (a higher-priority branch took
over: the budget, an operator stop), `terminate()` stops its action where it is: the
motion stops, and the vacuum and jaws keep what they hold (nothing is let go over a
bin wall); putting it down is the wind-down branch's job (`trees/wind_down.py`).
"""
from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass
from typing import ClassVar

import py_trees
from py_trees.common import Access, Status

from hal.actions import Action, ActionState, ActionStopped
from hal.errors import HalError, ProtectiveStop, SafetyViolation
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
    protective: bool = False  # a protective stop (a collision, an e-stop): the recovery latches it


@dataclass(frozen=True)
class RefusalRecord:
    """A motion the safety layer refused: nothing was sent, no device is at fault."""

    device: str
    operation: str
    detail: str
    node: str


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
        for key in ("fault", "refusal"):
            if key not in self.WRITES:
                self.bb.register_key(key=key, access=Access.WRITE)
        if "source" not in self.WRITES and "source" not in self.READS:
            self.bb.register_key(key="source", access=Access.READ)
        self.task: TaskContext | None = None
        self._routine: Generator | None = None  # the running step() generator
        self._action: Action | None = None  # the action it waits on

    def setup(self, **kwargs) -> None:
        task = kwargs.get("task")
        if not isinstance(task, TaskContext):
            raise TypeError(f"{self.name}: setup needs task=TaskContext(...), got {type(task).__name__}")
        self.task = task

    def update(self) -> Status:
        assert self.task is not None, f"{self.name}: setup() was not called"
        try:
            if self._routine is None:
                self.feedback_message = ""  # never show the last run's message as this one's
                out = self.step()
                if not isinstance(out, Generator):
                    return out
                self._routine = out
            return self._resume()
        except HalError as exc:
            self._abandon()
            self.feedback_message = f"device error: {exc}"
            self.bb.fault = DeviceFaultRecord(exc.device, exc.operation, type(exc).__name__, exc.detail, self.name,
                                              isinstance(exc, ProtectiveStop))
            if not getattr(exc, "reported", False):  # `degrade` reported it already
                self.task.emit("fault", node=self.name, device=exc.device, operation=exc.operation,
                               error=type(exc).__name__, detail=exc.detail)
            return Status.FAILURE
        except SafetyViolation as exc:  # not a fault: nothing to recover, the candidate is abandoned
            self._abandon()
            self.feedback_message = f"refused: {exc}"
            self.bb.refusal = RefusalRecord(exc.device, exc.operation, exc.detail, self.name)
            self.task.emit("refused", node=self.name, device=exc.device, operation=exc.operation, detail=exc.detail)
            return Status.FAILURE

    def _resume(self) -> Status:
        """Poll the action the routine waits on; once it is done, run the routine on to its
        next action, which is polled at once while the tick has time left (a motion
        follows the contact that ended the one before, as a robot controller queues
        them), else RUNNING until the next tick; or to its end (its status)."""
        assert self._routine is not None
        while True:
            reply, error = None, None
            action = self._action
            if action is not None:
                dt = self._time_left()
                if dt <= 0.0:
                    return Status.RUNNING  # this tick's time is used: the action goes on next tick
                action.poll(dt)
                if action.running:
                    return Status.RUNNING
                self._action = None
                if action.state is ActionState.SUCCEEDED:
                    reply = action.result
                else:
                    error = action.error or ActionStopped(action.device, action.operation, "stopped")
            try:
                item = self._routine.throw(error) if error is not None else self._routine.send(reply)
            except StopIteration as done:
                self._routine = None
                if not isinstance(done.value, Status):
                    raise TypeError(f"{self.name}: step() returned {done.value!r}, not a Status") from None
                return done.value
            except BaseException:
                self._routine = None
                raise
            if not isinstance(item, Action):
                self._abandon()
                raise TypeError(f"{self.name}: step() yielded {item!r}; a behaviour yields the actions it starts")
            self._action = item

    def _time_left(self) -> float:
        """How far the running action may go in this tick: to the tick's end on a simulated
        clock; one period on a wall clock (real devices move on their own)."""
        deadline = self.task.tick_deadline
        if deadline is None:
            return self.task.tick_s
        return deadline - self.task.clock.now() - 1e-9

    def _abandon(self) -> None:
        """Stop the running action where it is and close the routine (its `finally`s run)."""
        action, routine = self._action, self._routine
        self._action, self._routine = None, None
        try:
            if action is not None:
                action.stop()
        finally:
            if routine is not None:
                routine.close()

    def terminate(self, new_status: Status) -> None:
        """Halted while running (`new_status` INVALID): stop what this behaviour started."""
        if self._routine is not None or self._action is not None:
            running = self._action
            self._abandon()
            if new_status is Status.INVALID and self.task is not None:
                self.task.emit("halted", node=self.name,
                               action=None if running is None else f"{running.device}.{running.operation}")

    def step(self) -> Status | Generator:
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

    def weigh(self, scale) -> Generator:
        """Grams on `scale` once it settles (within `MotionSettings.scale_timeout_s`); when it
        never settles, the last reading, and the trace says so (a `scale_unsettled` event).
        A scale that fails is reconnected and read once more: a weight lost to one timeout
        would leave an object unweighed, and weight is half of recognition. Failing again,
        the task goes on without its reading: None, as for a location without a scale
        (`degrade`). A routine: `grams = yield from self.weigh(scale)`."""
        for tries_left in (1, 0):
            try:
                r = yield scale.start_stable_reading(self.task.motion.scale_timeout_s)
                break
            except HalError as exc:
                self.degrade(exc, scale)
                if not tries_left or not scale.health().ok:
                    return None
        if not r.stable:
            self.task.emit("scale_unsettled", node=self.name, scale=scale.name, grams=round(float(r.grams), 1),
                           waited_s=self.task.motion.scale_timeout_s)
        return float(r.grams)

    def capture(self, cameras) -> Generator:
        """A frame from each camera that answers; a camera that fails is reconnected and left
        out of this capture (`degrade`). Raises the last error when none answers. A routine."""
        frames, error = [], None
        for camera in cameras:
            try:
                frames.append((yield camera.start_capture()))
            except HalError as exc:
                self.degrade(exc, camera)
                error = exc
        if not frames and error is not None:
            raise error
        return frames

    def degrade(self, exc: HalError, device) -> None:
        """A sensor failed (a camera, a scale): the fault is reported as any other, the device
        is reconnected at once (one try: a sensor's reconnect is quick), and the behaviour
        goes on without that reading. The trace has the `fault` (with `degraded`) and the
        `recovery`; a device that stays down is left to the recovery subtree next time."""
        self.task.emit("fault", node=self.name, device=exc.device, operation=exc.operation,
                       error=type(exc).__name__, detail=exc.detail, degraded=True)
        exc.reported = True  # type: ignore[attr-defined]  (raised again when no camera answers: counted once)
        try:
            device.recover()
        except HalError as again:
            self.task.emit("recovery", device=device.name, ok=False, tries=1, error=str(again))
        else:
            self.task.emit("recovery", device=device.name, ok=True, tries=1, after=type(exc).__name__)

    def read(self, key: str, default=None):
        """A blackboard value of this behaviour's namespace, or `default` if unset."""
        try:
            return self.bb.get(key)
        except KeyError:
            return default
