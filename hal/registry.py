"""Backends registered by name, per role, as python-can registers its interfaces.

A deployment names `backend = "sim"` for a device of role `arm`; `lookup("arm", "sim")`
imports and returns the class. Built-ins are listed here as import paths so that
looking one up imports only that backend (a real driver's library is never needed to
run the simulator). Third parties add backends through the `pickfirst.hal`
entry-point group, named "<role>.<backend>":

    [project.entry-points."pickfirst.hal"]
    "arm.ur_rtde" = "my_package.ur:URArm"
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Callable, ClassVar, Protocol

from hal.interfaces import ROLES, Device
from hal.safety import SafetyEnvelope
from hal.types import ToolSpec

ENTRY_POINT_GROUP = "pickfirst.hal"

BUILTIN_BACKENDS: dict[tuple[str, str], str] = {
    ("arm", "sim"): "hal.backends.sim:SimArm",
    ("suction", "sim"): "hal.backends.sim:SimSuctionCup",
    ("gripper", "sim"): "hal.backends.sim:SimGripper",
    ("scale", "sim"): "hal.backends.sim:SimScale",
    ("camera", "sim"): "hal.backends.sim:SimCamera",
    ("catalog", "sim"): "hal.backends.sim:SimCatalog",
    ("catalog", "folder"): "hal.backends.folder_catalog:FolderCatalog",
    ("ground_truth", "sim"): "hal.backends.sim:SimGroundTruth",
    ("gripper", "robotiq"): "hal.backends.robotiq_gripper:RobotiqGripper",
    ("suction", "epick"): "hal.backends.epick:EPickSuctionCup",
    ("scale", "mtsics"): "hal.backends.mtsics:MTSICSScale",
    ("scale", "canopen"): "hal.backends.canopen_scale:CANopenScale",
    ("camera", "replay"): "hal.backends.replay_camera:ReplayCamera",
    ("camera", "realsense"): "hal.backends.realsense:RealSenseCamera",
    ("arm", "abb"): "hal.backends.abb:AbbRapidArm",
}

# Hooks for top-level deployment sections that a backend owns, run by the cell builder
# before any device is created: `hook(context, devices)` with `devices` = {name: (role,
# backend, options)} returns {device name: option overrides}. `[emulation]` starts the
# protocol emulators on the pybullet cell and points the real drivers at them.
SECTION_HOOKS: dict[str, str] = {
    "emulation": "hal.backends.emulation:prepare",
}

_registered: dict[tuple[str, str], str | type] = {}

REQUIRED = object()


@dataclass(frozen=True)
class Option:
    """One backend option: its TOML type(s), default (REQUIRED if none) and meaning."""

    kind: type | tuple[type, ...]
    default: Any = REQUIRED
    doc: str = ""
    minimum: float | None = None  # numbers: the smallest value allowed

    @property
    def required(self) -> bool:
        return self.default is REQUIRED


@dataclass
class LocationInfo:
    """A place objects rest in (tote, storage bin, order box), as the deployment declares it."""

    name: str
    kind: str  # "source" (the stow task's tote), "storage" (bins) or "box" (the pick task's order boxes)
    center: tuple[float, float, float]  # floor centre, metres
    size: tuple[float, float]  # inner x, y extent, metres
    wall_height: float
    cameras: list[str] = field(default_factory=list)
    scale: str | None = None

    def covers(self, xy) -> bool:
        """Whether the point `xy` (x, y in metres; more coordinates are ignored) lies over
        the location's opening: what is let go there falls in."""
        return (abs(float(xy[0]) - self.center[0]) <= self.size[0] / 2
                and abs(float(xy[1]) - self.center[1]) <= self.size[1] / 2)


@dataclass
class BackendContext:
    """What a backend may need besides its own options: the cell's layout, the
    safety envelope, the deployment's free-form sections, and resources shared
    between devices of one deployment (one simulator for all sim devices)."""

    locations: dict[str, LocationInfo]
    safety: SafetyEnvelope
    sections: dict[str, dict[str, Any]] = field(default_factory=dict)
    overrides: dict[str, Any] = field(default_factory=dict)
    tools: tuple[ToolSpec, ...] = ()  # the deployment's [tools.NAME] (the cell builder declares them to the arm)
    _shared: dict[str, Any] = field(default_factory=dict)
    _closers: list[Callable[[], None]] = field(default_factory=list)

    def shared(self, key: str, factory: Callable[[], Any], close: Callable[[Any], None] | None = None) -> Any:
        if key not in self._shared:
            self._shared[key] = factory()
            if close is not None:
                obj = self._shared[key]
                self._closers.append(lambda: close(obj))
        return self._shared[key]

    def close_shared(self) -> None:
        while self._closers:
            self._closers.pop()()
        self._shared.clear()


class BackendClass(Protocol):
    OPTIONS: ClassVar[dict[str, Option]]

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> Device: ...


def register(role: str, backend: str, target: str | type) -> None:
    """Register a backend class (or "module:Class" path) for a role under a name."""
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}; roles are {', '.join(sorted(ROLES))}")
    _registered[(role, backend)] = target


def _entry_point_backends() -> dict[tuple[str, str], str]:
    found: dict[tuple[str, str], str] = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        role, _, backend = ep.name.partition(".")
        if role and backend:
            found[(role, backend)] = ep.value
    return found


def _all() -> dict[tuple[str, str], str | type]:
    table: dict[tuple[str, str], str | type] = dict(BUILTIN_BACKENDS)
    table.update(_entry_point_backends())
    table.update(_registered)
    return table


def available(role: str) -> list[str]:
    """Names of the backends for `role`, sorted."""
    return sorted(name for (r, name) in _all() if r == role)


def section_hook(section: str) -> Callable[..., dict[str, dict[str, Any]]] | None:
    """The hook of a top-level section (see SECTION_HOOKS), or None if it has none."""
    target = SECTION_HOOKS.get(section)
    if target is None:
        return None
    module_name, _, attr = target.partition(":")
    return getattr(importlib.import_module(module_name), attr)


def lookup(role: str, backend: str) -> type:
    """The backend class for (role, backend). KeyError if none is registered."""
    target = _all().get((role, backend))
    if target is None:
        raise KeyError(backend)
    if isinstance(target, str):
        module_name, _, attr = target.partition(":")
        target = getattr(importlib.import_module(module_name), attr)
    expected = ROLES[role]
    if not (isinstance(target, type) and issubclass(target, expected)):
        found = getattr(target, "__name__", repr(target))
        raise TypeError(f"backend {backend!r} for role {role!r} is {found}, not a subclass of {expected.__name__}")
    return target
