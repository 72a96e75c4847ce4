"""Actions: commands a device has started and the tree polls, tick by tick.

A motion, a gripper stroke, the vacuum building up, a capture, a scale settling: each
takes time on the device. `Device.start_*` methods start one and return an `Action`
at once; the caller polls it (`poll`), reads its outcome when it is done (`value`), or
stops it (`stop`). The blocking methods (`Arm.move_to`, ...) are `start_...().wait()`,
for scripts and tests.

    RUNNING --poll--> SUCCEEDED (value)     an action is polled until it leaves RUNNING;
       |         \\-> FAILED (a HalError)   a failure has already put the device in FAULT
       `--stop()---> STOPPED                 `stop()` halts the device where it is

Backends write an operation as a *routine*: a generator that does one slice of the work
each time it is resumed and yields how many seconds that slice stands for, then
returns the result. How the seconds are read depends on whose clock runs the device:

- `SimulatedAction` (the pybullet cell): a slice is one physics step and yields the
  step's simulated seconds; `poll(dt)` runs slices until `dt` simulated seconds have
  passed, so the world moves exactly as far as the tick said, and no further.
- `PolledAction` (devices on a wall clock: Modbus grippers, scales): a slice is one
  exchange and yields the seconds to wait before the next; `poll` runs a slice only
  when that wait is over and never sleeps, `wait` sleeps.
- `ThreadAction` (the ABB RAPID exchange): the blocking exchange runs in a worker
  thread from the start; `poll` looks at it, `stop` uses the backend's stop channel.

Closing a routine (`stop`) raises GeneratorExit at its yield: a routine stops its
device there (`finally:` or `except GeneratorExit:`), as a Robotiq routine clears rGTO.
"""
from __future__ import annotations

import enum
import threading
import time
from collections.abc import Callable, Generator
from contextlib import nullcontext
from typing import Any, Generic, TypeVar

from hal.errors import HalError

T = TypeVar("T")

#: A backend's operation: yields seconds per slice, returns the result.
Routine = Generator[float, None, T]


class ActionState(enum.Enum):
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    STOPPED = "stopped"


class ActionStopped(HalError):
    """`value()` of an action that was stopped before it finished (not a device fault)."""


class Action(Generic[T]):
    """A started device command. Subclasses implement `_advance` and `_halt`."""

    def __init__(self, device: str, operation: str) -> None:
        self.device = device
        self.operation = operation
        self.state = ActionState.RUNNING
        self.result: T | None = None
        self.error: HalError | None = None
        self.started = time.monotonic()
        self._callbacks: list[Callable[["Action[T]"], None]] = []

    # -- asking ---------------------------------------------------------------------
    @property
    def running(self) -> bool:
        return self.state is ActionState.RUNNING

    @property
    def done(self) -> bool:
        return self.state is not ActionState.RUNNING

    def value(self) -> T:
        """The result of a finished action; raises its HalError if it failed, ActionStopped if stopped."""
        if self.state is ActionState.SUCCEEDED:
            return self.result  # type: ignore[return-value]
        if self.state is ActionState.FAILED:
            assert self.error is not None
            raise self.error
        if self.state is ActionState.STOPPED:
            raise ActionStopped(self.device, self.operation, "stopped before it finished")
        raise RuntimeError(f"{self.device}: {self.operation} is still running")

    # -- driving --------------------------------------------------------------------
    def poll(self, dt: float = 0.0) -> ActionState:
        """Let the action progress (by up to `dt` seconds of a simulated device's time;
        a real device moves on its own) and return its state. Never blocks for long."""
        if self.running:
            self._advance(dt)
        return self.state

    def wait(self, timeout: float | None = None) -> T:
        """Block until the action is done (stopping it after `timeout` seconds), then `value()`."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.running:
            if deadline is not None and time.monotonic() >= deadline:
                self.stop()
                break
            self._block()
        return self.value()

    def stop(self) -> None:
        """Halt the device where it is (motion stopped; the jaws and vacuum keep what they
        hold). No effect on an action that is done."""
        if not self.running:
            return
        try:
            self._halt()
        finally:
            if self.running:
                self._finish(ActionState.STOPPED)

    def progress(self) -> Any:
        """What the device reports of the running command so far (the ABB arm: the logged
        pose and its age); None where it reports nothing."""
        return None

    def add_done_callback(self, fn: Callable[["Action[T]"], None]) -> None:
        """Call `fn(action)` once the action is done (at once if it is)."""
        if self.done:
            fn(self)
        else:
            self._callbacks.append(fn)

    # -- for subclasses -------------------------------------------------------------
    def _advance(self, dt: float) -> None:
        raise NotImplementedError

    def _block(self) -> None:
        """One step of `wait`: progress, sleeping if that is how this device's time passes."""
        self._advance(float("inf"))

    def _halt(self) -> None:
        raise NotImplementedError

    def _finish(self, state: ActionState, result: Any = None, error: HalError | None = None) -> None:
        self.result, self.error, self.state = result, error, state
        callbacks, self._callbacks = self._callbacks, []
        for fn in callbacks:
            try:
                fn(self)
            except Exception:  # an observer (the trace) must not change what the device does
                pass

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.device}.{self.operation}: {self.state.value})"


class _RoutineAction(Action[T]):
    """An action whose work is a routine, each slice run inside the device's fault handling."""

    def __init__(self, device: Any, operation: str, routine: Routine, lock: Any = None) -> None:
        super().__init__(device.name, operation)
        self._owner = device
        self._routine = routine
        self._lock = lock if lock is not None else nullcontext()

    def _slice(self) -> float | None:
        """Run one slice; None once the action is done."""
        try:
            with self._lock, self._owner._faults(self.operation):
                seconds = next(self._routine)
        except StopIteration as done:
            self._finish(ActionState.SUCCEEDED, done.value)
            return None
        except HalError as exc:
            self._finish(ActionState.FAILED, error=exc)
            return None
        return float(seconds or 0.0)

    def _halt(self) -> None:
        try:
            with self._lock:
                self._routine.close()
        except HalError as exc:  # stopping failed too: the device is in trouble
            self._finish(ActionState.FAILED, error=exc)


class SimulatedAction(_RoutineAction[T]):
    """A routine on a simulated device: slices are physics steps, yielding their seconds."""

    def _advance(self, dt: float) -> None:
        passed = 0.0
        while self.running:
            seconds = self._slice()
            if seconds is None:
                return
            passed += seconds
            if passed >= dt - 1e-9:
                return


class PolledAction(_RoutineAction[T]):
    """A routine on a wall-clock device: a slice runs when the wait it asked for is over."""

    def __init__(self, device: Any, operation: str, routine: Routine, lock: Any = None,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep) -> None:
        super().__init__(device, operation, routine, lock)
        self._clock, self._sleep = clock, sleep
        self._due = clock()

    def _advance(self, dt: float) -> None:
        if self._clock() < self._due:
            return
        seconds = self._slice()
        if seconds is not None:
            self._due = self._clock() + seconds

    def _block(self) -> None:
        pause = self._due - self._clock()
        if pause > 0:
            self._sleep(pause)
        self._advance(0.0)


class ThreadAction(Action[T]):
    """A blocking exchange run in a worker thread; `stop_fn` stops the device from outside it."""

    def __init__(self, device: Any, operation: str, fn: Callable[[], T],
                 stop_fn: Callable[[], None] | None = None, progress: Callable[[], Any] | None = None) -> None:
        super().__init__(device.name, operation)
        self._owner = device
        self._stop_fn = stop_fn
        self._progress = progress
        self._outcome: tuple[ActionState, Any, HalError | None] | None = None
        self._thread = threading.Thread(target=self._work, args=(fn,), name=f"{device.name}-{operation}",
                                        daemon=True)
        self._thread.start()

    def _work(self, fn: Callable[[], T]) -> None:
        try:
            with self._owner._faults(self.operation):
                result = fn()
        except HalError as exc:
            self._outcome = (ActionState.FAILED, None, exc)
        except BaseException as exc:  # a bug in the backend: fail the action, name it
            self._outcome = (ActionState.FAILED, None,
                             HalError(self.device, self.operation, f"{type(exc).__name__}: {exc}"))
        else:
            self._outcome = (ActionState.SUCCEEDED, result, None)

    def progress(self) -> Any:
        return None if self._progress is None else self._progress()

    def _advance(self, dt: float) -> None:
        if self._outcome is not None:
            self._finish(*self._outcome)

    def _block(self) -> None:
        self._thread.join(0.05)
        self._advance(0.0)

    def _halt(self) -> None:
        if self._stop_fn is not None:
            self._stop_fn()
        self._thread.join(5.0)
        if self._outcome is not None and self._outcome[0] is ActionState.FAILED:
            self._finish(*self._outcome)  # the device failed while stopping: say so


def immediate(fn: Callable[[], T]) -> Routine:
    """A routine of one slice: `fn()` runs on the first poll (a device call that does not
    take long enough to be worth slicing: a capture, a reading)."""
    return fn()
    yield 0.0  # noqa: unreachable; makes this a generator


class FailedAction(Action[Any]):
    """Stands for an action that a fault injection fails on its first poll (`hal.faults`):
    the real action has been started and is stopped there, as a device that faults
    mid-command."""

    def __init__(self, device: Any, inner: Action[Any], error: HalError) -> None:
        super().__init__(inner.device, inner.operation)
        self._owner, self._inner, self._error = device, inner, error

    def _advance(self, dt: float) -> None:
        self._inner.poll(dt)
        self._inner.stop()
        try:
            with self._owner._faults(self.operation):  # the device goes to FAULT, as if it had failed
                raise self._error
        except HalError:
            pass
        self._finish(ActionState.FAILED, error=self._error)

    def _halt(self) -> None:
        self._inner.stop()


class Timer(Action[None]):
    """Waits `seconds` on `clock` (the run's clock: simulated seconds in sim, where the
    runner's ticks make them pass). No device: stopping it stops nothing."""

    def __init__(self, seconds: float, clock: Callable[[], float], sleep: Callable[[float], None] = time.sleep) -> None:
        super().__init__("timer", f"wait {seconds:g} s")
        self._clock, self._sleep = clock, sleep
        self._deadline = clock() + float(seconds)

    def _advance(self, dt: float) -> None:
        if self._clock() >= self._deadline - 1e-9:
            self._finish(ActionState.SUCCEEDED)

    def _block(self) -> None:
        self._sleep(max(0.0, self._deadline - self._clock()))
        self._advance(0.0)

    def _halt(self) -> None:
        pass


def run_blocking(routine: Routine, sleep: Callable[[float], None] = time.sleep) -> Any:
    """Run a wall-clock routine to its end in the caller's thread, sleeping as it asks."""
    while True:
        try:
            seconds = next(routine)
        except StopIteration as done:
            return done.value
        if seconds:
            sleep(seconds)
