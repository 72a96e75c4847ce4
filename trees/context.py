"""What the behaviours of a task share: the cell, the planner, the clock, settings.

The runner builds one `TaskContext` and hands it to every behaviour through py_trees'
`setup(task=...)`. Behaviours never look devices up anywhere else. The planner and
clock are typed as protocols: trees depend on their shape, not on the executive.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from hal.cell import Cell

SAFE_Z = 0.35  # metres: travel height above the bins' floors, clear of walls with an object held


class ClockLike(Protocol):
    def now(self) -> float: ...


class PlannerLike(Protocol):
    def decide(self, proposals: Sequence[Any]) -> Any:
        """-> an object with alternatives, considered, suppressed, explanation, gammas (executive.planner.Decision)."""
        ...

    def record(self, proposal: Any, success: bool, reason: str = "") -> Any: ...

    def reject(self, proposal: Any, reason: str) -> Any: ...

    def choose_bin(self, storage: Sequence[str]) -> str: ...

    def place_spot(self, center: Sequence[float], size: Sequence[float], index: int | None = None) -> np.ndarray: ...

    def placed(self, bin_name: str) -> int: ...


class StateLike(Protocol):
    """executive.state.StateTracker, as the tree uses it."""

    def move(self, item: str, source: str, target: str, time: float = 0.0) -> Any: ...

    def check(self, change: Any, measured: dict[str, float]) -> list[Any]: ...

    def touch(self, location: str, time: float = 0.0) -> Any: ...


@dataclass
class PerceptionSettings:
    heightmap_resolution: float = 0.002
    max_proposals: int = 100
    proposal_spacing_px: int = 12
    lip_margin_px: int = 6
    empty_cells: int = 150


@dataclass
class MotionSettings:
    safe_z: float = SAFE_Z
    approach_distance: float = 0.08  # pre-approach stand-off along the tool axis, metres
    approach_overshoot: float = 0.03  # guarded move goes this far past the surface
    approach_speed: float = 0.15  # m/s for guarded approaches
    place_speed: float = 0.3


@dataclass
class TaskContext:
    cell: Cell
    planner: PlannerLike
    clock: ClockLike
    budget_s: float
    perception: PerceptionSettings = field(default_factory=PerceptionSettings)
    motion: MotionSettings = field(default_factory=MotionSettings)
    recognizer: Any = None  # perception.recognition.ProductIndex, built by the runner
    masses: dict[str, float] = field(default_factory=dict)  # catalog weights, kg
    state: StateLike | None = None  # what is where; None: not tracked
    started_at: float = 0.0
    emit: Callable[..., None] = lambda kind, **data: None  # events for the trace
    sleep: Callable[[float], None] = time.sleep  # waits (recovery backoff); tests pass a fake

    def elapsed(self) -> float:
        return self.clock.now() - self.started_at
