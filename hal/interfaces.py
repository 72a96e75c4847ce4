"""The HAL contract: one abstract class per device role, and the device lifecycle.

Lifecycle (as ros2_control's hardware components):

    UNCONFIGURED --configure--> INACTIVE --activate--> ACTIVE
         ^                         ^  \\                  |
         |                         |   `---deactivate-----'
         `----- recover() ---- FAULT     any --close--> CLOSED

Backends implement the underscored hooks (`_on_configure`, `_move_to`, ...); the public
methods here check the state, enforce the safety envelope and turn a backend's
HalError into the FAULT state, so every backend behaves the same to its callers.

Operations that take time (motions, gripper strokes, suction, captures, a scale
settling) are actions (`hal/actions.py`): `start_move_to(...)` returns an `Action` the
caller polls; `move_to(...)` is `start_move_to(...).wait()`. A backend that can do
better than one blocking call overrides `_start_<operation>` with a routine of its own
(the sim steps physics per slice, the Robotiq driver polls its status registers, the
ABB driver runs the RAPID exchange in a thread); the default runs the blocking hook
(`_move_to`, ...) in one slice.
"""
from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import numpy as np

from hal.actions import Action, ActionState, PolledAction, Routine, immediate
from hal.errors import DeviceDisconnected, DeviceFault, DeviceTimeout, HalError, LifecycleError
from hal.safety import Body, BodyBox, SafetyEnvelope, held_box, tool_box
from hal.types import (
    GripperReading,
    GuardedMoveResult,
    Intrinsics,
    Pose,
    ProductItem,
    RGBDFrame,
    ScaleReading,
    SuctionReading,
    ToolSpec,
)

T = TypeVar("T")


class LifecycleState(enum.Enum):
    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    FAULT = "fault"
    CLOSED = "closed"


@dataclass(frozen=True)
class Health:
    state: LifecycleState
    ok: bool
    detail: str = ""


class Device(ABC):
    """A named device with an explicit lifecycle. Subclasses set `role`."""

    role: ClassVar[str] = "device"

    def __init__(self, name: str) -> None:
        self.name = name
        self._state = LifecycleState.UNCONFIGURED
        self._last_error: HalError | None = None

    # -- lifecycle ---------------------------------------------------------------
    @property
    def state(self) -> LifecycleState:
        return self._state

    def configure(self) -> None:
        self._transition("configure", {LifecycleState.UNCONFIGURED}, self._on_configure, LifecycleState.INACTIVE)

    def activate(self) -> None:
        self._transition("activate", {LifecycleState.INACTIVE}, self._on_activate, LifecycleState.ACTIVE)

    def deactivate(self) -> None:
        self._transition("deactivate", {LifecycleState.ACTIVE}, self._on_deactivate, LifecycleState.INACTIVE)

    def close(self) -> None:
        """Release the transport. Idempotent; never raises for a device already gone."""
        if self._state is LifecycleState.CLOSED:
            return
        try:
            self._on_close()
        finally:
            self._state = LifecycleState.CLOSED

    def recover(self) -> None:
        """From FAULT (or any state but CLOSED): close the transport, configure and activate again."""
        if self._state is LifecycleState.CLOSED:
            raise LifecycleError(self.name, "recover", "device is closed")
        try:
            self._on_close()
        except HalError:
            pass
        self._state = LifecycleState.UNCONFIGURED
        self.configure()
        self.activate()
        self._last_error = None

    def health(self) -> Health:
        ok = self._state is LifecycleState.ACTIVE
        detail = str(self._last_error) if self._last_error else ""
        return Health(self._state, ok, detail)

    # -- hooks for backends ------------------------------------------------------
    def _on_configure(self) -> None:
        """Open the transport and check the device answers."""

    def _on_activate(self) -> None:
        """Enable the device (motors, vacuum pump, streaming)."""

    def _on_deactivate(self) -> None:
        """Disable the device, keeping the transport open."""

    def _on_close(self) -> None:
        """Release the transport."""

    # -- helpers -----------------------------------------------------------------
    def _transition(self, operation: str, allowed: set[LifecycleState], hook: Callable[[], None],
                    target: LifecycleState) -> None:
        if self._state not in allowed:
            expected = " or ".join(s.value for s in sorted(allowed, key=lambda s: s.value))
            raise LifecycleError(self.name, operation, f"state is {self._state.value}, expected {expected}")
        with self._faults(operation):
            hook()
        self._state = target

    @contextmanager
    def _faults(self, operation: str) -> Iterator[None]:
        """Put the device in FAULT when a call fails for a device reason."""
        try:
            yield
        except (DeviceFault, DeviceDisconnected, DeviceTimeout) as exc:
            self._last_error = exc
            self._state = LifecycleState.FAULT
            raise

    def _call(self, operation: str, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """Run a device operation: ACTIVE required, faults recorded."""
        if self._state is not LifecycleState.ACTIVE:
            raise LifecycleError(self.name, operation, f"state is {self._state.value}, expected active")
        with self._faults(operation):
            return fn(*args, **kwargs)

    def _begin(self, operation: str, factory: Callable[..., Action[T]], *args: Any) -> Action[T]:
        """Start an action: ACTIVE required; `factory(*args)` (a `_start_...` hook) builds it.
        The one choke point of every action, as `_call` is of every call (hal.faults)."""
        if self._state is not LifecycleState.ACTIVE:
            raise LifecycleError(self.name, operation, f"state is {self._state.value}, expected active")
        with self._faults(operation):
            return factory(*args)

    def _action(self, operation: str, routine: Routine) -> Action[Any]:
        """The action that runs `routine` on this device's clock (a wall clock; the sim
        devices run theirs on simulated time)."""
        return PolledAction(self, operation, routine)

    def _once(self, operation: str, fn: Callable[..., T], *args: Any) -> Action[T]:
        """An action of one slice that calls a blocking hook (the default `_start_...`)."""
        return self._action(operation, immediate(lambda: fn(*args)))


def check_fresh(device: str, operation: str, timestamp: float, now: float, max_age: float) -> None:
    """A stale reading is a fault, not a value."""
    age = now - timestamp
    if age > max_age:
        raise DeviceFault(device, operation, f"reading is {age:.3f} s old (limit {max_age:.3f} s)")


class Arm(Device):
    """A position-controlled arm moving a tool centre point (TCP) in world coordinates.

    Every motion is checked against the safety envelope along its whole path before the
    backend sees it (`hal/safety.py`): from the pose the arm is known to be at, with the
    active tool's box and the held object's box (`hold`). An arm may carry several tools
    (the ARC cell's suction cup and parallel jaws), each with its own TCP: the deployment
    declares them (`[tools.NAME]`, `declare_tools`), `tools()` names them, `set_tool`
    makes one the TCP that poses and moves refer to. An arm with none declared has the
    backend's own ("tool0" for one tool).
    """

    role = "arm"

    def __init__(self, name: str, safety: SafetyEnvelope | None = None, speed: float | None = None) -> None:
        super().__init__(name)
        self.safety = safety or SafetyEnvelope()
        self._speed = speed if speed is not None else self.safety.max_speed
        self._tool: str | None = None
        self._specs: dict[str, ToolSpec] = {}
        self._held: BodyBox | None = None
        self._known: Pose | None = None  # where the last motion ended (None: ask the arm)

    # -- tools -------------------------------------------------------------------------
    def declare_tools(self, specs: Sequence[ToolSpec]) -> None:
        """The deployment's tools, before configure; the backend may refuse one it cannot carry."""
        for spec in specs:
            self._accept_tool(spec)
        self._specs = {spec.name: spec for spec in specs}
        self._tool = None

    def tools(self) -> tuple[str, ...]:
        """Names of the tools this arm carries, the first being active after configure."""
        return tuple(self._specs) if self._specs else self._tools()

    def tool_spec(self, name: str | None = None) -> ToolSpec:
        """The declaration of tool `name` (the active one by default); a bare spec for an
        undeclared backend tool."""
        name = self.tool if name is None else name
        return self._specs.get(name) or ToolSpec(name)

    @property
    def tool(self) -> str:
        """The active tool (its TCP is what poses and moves refer to)."""
        return self._tool if self._tool is not None else self.tools()[0]

    def start_set_tool(self, name: str) -> Action[None]:
        """Start making `name` the active tool (it is, once the action succeeds); a tool
        change of the backend may move nothing else."""
        if name not in self.tools():
            raise ValueError(f"{self.name}: no tool {name!r}; tools are {list(self.tools())}")
        if name == self.tool:
            return self._action("set_tool", immediate(lambda: None))
        action = self._begin("set_tool", self._start_set_tool, name)

        def changed(done: Action[None]) -> None:
            self._known = None  # the TCP moved to another point of the flange
            if done.state is ActionState.SUCCEEDED:
                self._tool = name

        action.add_done_callback(changed)
        return action

    def set_tool(self, name: str) -> None:
        """Make `name` the active tool; a tool change of the backend may move nothing else."""
        self.start_set_tool(name).wait()

    def _start_set_tool(self, name: str) -> Action[None]:
        return self._once("set_tool", self._set_tool, name)

    def _tools(self) -> tuple[str, ...]:
        return ("tool0",)

    def _accept_tool(self, spec: ToolSpec) -> None:
        """Raise ValueError for a declared tool this backend cannot carry."""

    def _set_tool(self, name: str) -> None:
        """Switch the backend's TCP. Single-tool arms never get here."""

    # -- what moves with the TCP ------------------------------------------------------
    def hold(self, extent: Sequence[float] | None) -> None:
        """The object the tool now holds, as an (x, y, depth) box beyond the TCP along the
        tool axis (None: nothing), so that the safety checks keep it in the workspace too."""
        self._held = None if extent is None else held_box(extent)

    @property
    def held_extent(self) -> BodyBox | None:
        return self._held

    def body(self, guarded: bool = False, tool: str | None = None) -> Body:
        """The moving body the safety checks: the tool's box (the active one's by default) and
        the held object's; in a guarded move, which is meant to end where what is held
        touches down, the held object's footprint only (at the TCP), not its depth."""
        spec = self.tool_spec(tool)
        body = Body(() if spec.extent is None else (tool_box(spec.extent),))
        held = self._held
        if guarded and held is not None:
            held = BodyBox(held.min, (held.max[0], held.max[1], held.min[2] + 1e-3))
        return body.with_box(held)

    # -- motion -----------------------------------------------------------------------
    @property
    def speed(self) -> float:
        return self._speed

    def set_speed(self, speed: float) -> None:
        self.safety.check_speed(self.name, "set_speed", speed)
        self._speed = float(speed)

    def pose(self) -> Pose:
        pose = self._call("pose", self._pose)
        self._known = pose
        return pose

    def joints(self) -> tuple[float, ...]:
        return self._call("joints", self._joints)

    def check_path(self, waypoints: Sequence[Pose], speed: float | None = None, operation: str = "move_to",
                   from_here: bool = True, tool: str | None = None) -> None:
        """Raise SafetyViolation unless the straight moves through `waypoints` (from where the
        arm is, or from the first waypoint) stay in the envelope, with `tool` (the active one
        by default) and what it holds: what a planner asks before it commits to a candidate."""
        v = self._speed if speed is None else float(speed)
        start = self._start_pose() if from_here else None
        body = self.body(operation == "guarded_move", tool)
        for target in waypoints:
            self.safety.check_move(self.name, operation, target, v, start, body)
            start = target

    def start_move_to(self, target: Pose, speed: float | None = None) -> Action[Pose]:
        """Start a straight-line TCP move to `target`; the action's value is the pose reached."""
        v = self._speed if speed is None else float(speed)
        self._check_motion("move_to", target, v, self.body())
        return self._track(self._begin("move_to", self._start_move_to, target, v), lambda pose: pose)

    def start_guarded_move(self, target: Pose, speed: float | None = None) -> Action[GuardedMoveResult]:
        """Start a move towards `target` that stops at the first contact."""
        v = self._speed if speed is None else float(speed)
        self._check_motion("guarded_move", target, v, self.body(guarded=True))
        return self._track(self._begin("guarded_move", self._start_guarded_move, target, v),
                           lambda result: result.pose)

    def _check_motion(self, operation: str, target: Pose, speed: float, body: Body) -> None:
        """The end point first (refused without a word to the arm), then the whole path."""
        self.safety.check_move(self.name, operation, target, speed, None, body)
        start = self._start_pose()
        if start is not None:
            self.safety.check_move(self.name, operation, target, speed, start, body)

    def _start_pose(self) -> Pose | None:
        """Where the next motion starts: where the last one ended, else the arm's answer. An
        arm that cannot say raises its error (the motion is not sent: its path cannot be
        checked); None only for an arm not active, which refuses the motion anyway."""
        if self._known is None and self._state is LifecycleState.ACTIVE:
            self.pose()
        return self._known

    def _track(self, action: Action[T], reached: Callable[[T], Pose]) -> Action[T]:
        """Remember where a motion ended; a stopped or failed one ended somewhere unknown."""
        self._known = None

        def ended(done: Action[T]) -> None:
            self._known = reached(done.result) if done.state is ActionState.SUCCEEDED else None

        action.add_done_callback(ended)
        return action

    def recover(self) -> None:
        self._known = None
        super().recover()

    def start_home(self) -> Action[Pose]:
        return self.start_move_to(self._home_pose())

    def move_to(self, target: Pose, speed: float | None = None) -> Pose:
        """Move the TCP in a straight line to `target`; returns the pose reached."""
        return self.start_move_to(target, speed).wait()

    def guarded_move(self, target: Pose, speed: float | None = None) -> GuardedMoveResult:
        """Move towards `target`, stopping at the first contact."""
        return self.start_guarded_move(target, speed).wait()

    def home(self) -> Pose:
        return self.move_to(self._home_pose())

    def _start_move_to(self, target: Pose, speed: float) -> Action[Pose]:
        return self._once("move_to", self._move_to, target, speed)

    def _start_guarded_move(self, target: Pose, speed: float) -> Action[GuardedMoveResult]:
        return self._once("guarded_move", self._guarded_move, target, speed)

    @abstractmethod
    def _pose(self) -> Pose: ...

    @abstractmethod
    def _joints(self) -> tuple[float, ...]: ...

    @abstractmethod
    def _move_to(self, target: Pose, speed: float) -> Pose: ...

    @abstractmethod
    def _guarded_move(self, target: Pose, speed: float) -> GuardedMoveResult: ...

    @abstractmethod
    def _home_pose(self) -> Pose: ...


class ParallelGripper(Device):
    role = "gripper"

    def start_open(self, width: float | None = None) -> Action[GripperReading]:
        return self._begin("open", self._start_open, width)

    def start_close_jaws(self, force: float | None = None) -> Action[GripperReading]:
        """Start closing until the fingers stop; the reading's `object_detected` says
        whether they stopped on something."""
        return self._begin("close_jaws", self._start_close_jaws, force)

    def open(self, width: float | None = None) -> GripperReading:
        return self.start_open(width).wait()

    def close_jaws(self, force: float | None = None) -> GripperReading:
        """Close until the fingers stop; `object_detected` says whether they stopped on something."""
        return self.start_close_jaws(force).wait()

    def _start_open(self, width: float | None) -> Action[GripperReading]:
        return self._once("open", self._open, width)

    def _start_close_jaws(self, force: float | None) -> Action[GripperReading]:
        return self._once("close_jaws", self._close_jaws, force)

    def reading(self) -> GripperReading:
        return self._call("reading", self._reading)

    def stroke(self) -> float:
        """The jaws' full opening, metres, as the device reports it or its declaration says:
        what the tree opens to and plans grasps against."""
        return self._call("stroke", self._full_opening)

    @abstractmethod
    def _full_opening(self) -> float: ...

    @abstractmethod
    def _open(self, width: float | None) -> GripperReading: ...

    @abstractmethod
    def _close_jaws(self, force: float | None) -> GripperReading: ...

    @abstractmethod
    def _reading(self) -> GripperReading: ...


class SuctionCup(Device):
    role = "suction"

    def start_on(self) -> Action[SuctionReading]:
        """Vacuum on; the action ends once the vacuum has built up (or cannot)."""
        return self._begin("on", self._start_set, True)

    def start_off(self) -> Action[SuctionReading]:
        return self._begin("off", self._start_set, False)

    def start_release(self) -> Action[SuctionReading]:
        """Vacuum off and blow off, so the object leaves the cup."""
        return self._begin("release", self._start_release)

    def on(self) -> SuctionReading:
        return self.start_on().wait()

    def off(self) -> SuctionReading:
        return self.start_off().wait()

    def release(self) -> SuctionReading:
        """Vacuum off and blow off, so the object leaves the cup."""
        return self.start_release().wait()

    def _start_set(self, on: bool) -> Action[SuctionReading]:
        return self._once("on" if on else "off", self._set, on)

    def _start_release(self) -> Action[SuctionReading]:
        return self._once("release", self._release)

    def reading(self) -> SuctionReading:
        return self._call("reading", self._reading)

    @abstractmethod
    def _set(self, on: bool) -> SuctionReading: ...

    @abstractmethod
    def _release(self) -> SuctionReading: ...

    @abstractmethod
    def _reading(self) -> SuctionReading: ...


class Scale(Device):
    role = "scale"

    def reading(self) -> ScaleReading:
        return self._call("reading", self._reading)

    def start_stable_reading(self, timeout_s: float = 3.0, poll_s: float = 0.1) -> Action[ScaleReading]:
        """Start waiting for the first stable reading within `timeout_s` (the scale settles
        after a change and while nothing touches what it weighs); the action's value is
        that reading, else the last one, `stable` False, for the caller to say so. It
        reads every `poll_s` while the time waited, summed in floating point, is under
        `timeout_s` (so up to one poll past it). Each reading is a `reading()` call."""
        if timeout_s < 0 or poll_s <= 0:
            raise ValueError(f"timeout_s must be >= 0 and poll_s > 0, got {timeout_s}, {poll_s}")
        return self._begin("stable_reading", self._start_stable_reading, float(timeout_s), float(poll_s))

    def stable_reading(self, timeout_s: float = 3.0, poll_s: float = 0.1) -> ScaleReading:
        """`start_stable_reading(...).wait()`."""
        return self.start_stable_reading(timeout_s, poll_s).wait()

    def _start_stable_reading(self, timeout_s: float, poll_s: float) -> Action[ScaleReading]:
        return self._action("stable_reading", self._settling(timeout_s, poll_s))

    def _settling(self, timeout_s: float, poll_s: float) -> Routine:
        waited = 0.0
        r = self.reading()
        while not r.stable and waited < timeout_s:
            yield from self._pass(poll_s)
            waited += poll_s
            r = self.reading()
        return r

    def _pass(self, seconds: float) -> Routine:
        """Let `seconds` pass between readings (a real scale waits; the sim's steps its world)."""
        yield seconds

    def tare(self) -> None:
        self._call("tare", self._tare)

    def zero(self) -> None:
        self._call("zero", self._zero)

    @abstractmethod
    def _reading(self) -> ScaleReading: ...

    @abstractmethod
    def _tare(self) -> None: ...

    @abstractmethod
    def _zero(self) -> None: ...


class RGBDCamera(Device):
    role = "camera"

    def start_capture(self) -> Action[RGBDFrame]:
        return self._begin("capture", self._start_capture)

    def capture(self) -> RGBDFrame:
        return self.start_capture().wait()

    def _start_capture(self) -> Action[RGBDFrame]:
        return self._once("capture", self._capture)

    def intrinsics(self) -> Intrinsics:
        return self._call("intrinsics", self._intrinsics)

    def pose(self) -> np.ndarray:
        """Camera-to-world 4x4 transform (metres)."""
        return self._call("pose", self._pose)

    @property
    @abstractmethod
    def serial(self) -> str: ...

    @abstractmethod
    def _capture(self) -> RGBDFrame: ...

    @abstractmethod
    def _intrinsics(self) -> Intrinsics: ...

    @abstractmethod
    def _pose(self) -> np.ndarray: ...


class ProductCatalog(Device):
    """Where product images and item weights come from (a folder, or the simulator's renders)."""

    role = "catalog"

    def items(self) -> list[ProductItem]:
        return self._call("items", self._items)

    @abstractmethod
    def _items(self) -> list[ProductItem]: ...


class GroundTruth(Device):
    """What really happened, for scoring a simulated run. Real cells have none."""

    role = "ground_truth"

    def held_object(self) -> str | None:
        """Name of the object attached to the tool now, if any."""
        return self._call("held_object", self._held_object)

    def last_picked(self) -> str | None:
        """Name of the object most recently attached to the tool (held or not)."""
        return self._call("last_picked", self._last_picked)

    def contents(self, location: str) -> list[str]:
        """Names of the objects resting in `location` now."""
        return self._call("contents", self._contents, location)

    def sim_time(self) -> float:
        return self._call("sim_time", self._sim_time)

    def let_time_pass(self, seconds: float) -> None:
        """Step the simulation by `seconds` with nothing commanded (the runner keeps its
        tick rate on simulated time with it)."""
        self._call("let_time_pass", self._let_time_pass, float(seconds))

    def _let_time_pass(self, seconds: float) -> None:
        raise NotImplementedError(f"{type(self).__name__} cannot let simulated time pass")

    @abstractmethod
    def _held_object(self) -> str | None: ...

    @abstractmethod
    def _last_picked(self) -> str | None: ...

    @abstractmethod
    def _contents(self, location: str) -> list[str]: ...

    @abstractmethod
    def _sim_time(self) -> float: ...


ROLES: dict[str, type[Device]] = {
    cls.role: cls for cls in (Arm, ParallelGripper, SuctionCup, Scale, RGBDCamera, ProductCatalog, GroundTruth)
}
