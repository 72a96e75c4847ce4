"""What the behaviours of a task share: the cell, the planner, the clock, settings.

The runner builds one `TaskContext` and hands it to every behaviour through py_trees'
`setup(task=...)`. Behaviours never look devices up anywhere else. The planner and
clock are typed as protocols: trees depend on their shape, not on the executive.
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Iterator, Protocol, Sequence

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

    def reject(self, proposal: Any, reason: str, blocked: bool = False) -> Any: ...

    def suppressed(self, proposal: Any) -> bool: ...

    def note_leak(self, colour: np.ndarray) -> None: ...

    def leak_factor(self, colour: np.ndarray) -> float: ...

    def choose_bin(self, storage: Sequence[str]) -> str: ...

    def place_spot(self, center: Sequence[float], size: Sequence[float], index: int | None = None) -> np.ndarray: ...

    def placed(self, bin_name: str) -> int: ...

    def place_index(self, bin_name: str) -> int: ...

    def note_pile_top(self, bin_name: str, index: int, z: float) -> None: ...


class GoalLike(Protocol):
    """executive.goals.StowGoal / PickGoal: what the task wants."""

    kind: str

    def next_source(self) -> str | None: ...

    def finished(self) -> str | None: ...

    def destination(self, item: str | None, source: str) -> str: ...

    def wanted_in(self, location: str) -> list[str]: ...

    def candidates(self, location: str) -> list[str] | None: ...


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
    seal_check: bool = True  # re-score suction proposals by perception.suction_quality
    max_grasp_proposals: int = 30
    grasp_spacing_cells: int = 10  # grasp centres at least this far apart on the heightmap
    target_weight: float = 0.7  # pick task: share of a proposal's score that depends on looking like a target
    empty_cells: int = 60
    depthless_below_cells: int = 1200  # see executive.config.PerceptionConfig
    finger_margin: float = 0.004  # see executive.config.PerceptionConfig
    floor_grasp_height: float = 0.008  # 0: thin objects need the usual 2 cm hill too


@dataclass
class MotionSettings:
    """How the tree moves the arm (the deployment's `[motion]`; the sim cell's values by
    default). The jaws' opening is not here: it is the gripper's stroke (`ParallelGripper.stroke`)."""

    MAY_BE_ZERO = ("approach_overshoot", "side_tilt_deg", "finger_floor_clearance", "flush_clearance",
                   "grasp_width_tolerance")

    safe_z: float = SAFE_Z
    approach_distance: float = 0.08  # pre-approach stand-off along the tool axis, metres
    approach_overshoot: float = 0.03  # guarded move goes this far past the surface
    approach_speed: float = 0.15  # m/s for guarded approaches
    place_speed: float = 0.3
    descend_speed: float = 0.5  # guarded descent from travel height to the pre-approach pose
    carry_speed_jaws: float = 0.5  # m/s: transfers with the jaws (a friction grip), not the arm's full speed
    leak_kpa: float = 5.0  # a failed seal with at least this vacuum is a leak (a porous surface)
    side_tilt_deg: float = 20.0  # suction side: the approach is this far below horizontal
    grasp_depth: float = 0.03  # grasp down: finger tips this far below the object's top
    grasp_margin: float = 0.02  # jaws open this much wider than the proposed opening
    grasp_width_tolerance: float = 0.008  # closed wider than the proposed opening + this: two objects, let go
    finger_thickness: float = 0.012  # across the jaw: what a flush grasp slides along the wall
    finger_floor_clearance: float = 0.004  # finger tips stop this far above the bin floor
    flush_clearance: float = 0.001  # flush grasp: wall-side finger this far off the wall
    disturbance_radius: float = 0.08  # a failed grasp may have pushed what lies this close to its centre
    scale_timeout_s: float = 3.0  # wait this long for a scale to settle before using an unsteady reading
    held_footprint: float = 0.08  # metres: the safety layer's box around a held object, across the tool axis
    # from the devices, not the deployment file: the jaws' full opening (ParallelGripper.stroke), set by the runner
    jaw_stroke: float | None = field(default=None, metadata={"from_device": True})


@dataclass
class PolicySettings:
    """The task's judgement calls (the deployment's `[policy]`): thresholds on weights and
    confidences that decide what the tree does next."""

    heavier_than_any_kg: float = 0.02  # weighs this much more than the heaviest candidate: more than one object
    back_in_source_g: float = 20.0  # after a drop, the source within this of its reading before the pick: fell back in;
    # at a capture, a source further than this from its last accounted reading had something leave or come in unseen
    by_weight_kg: float = 0.008  # a dropped object is named by weight only when one candidate is this close
    # A recognition less sure than this is ambiguous. 0.65, not 0.6: in 12 runs of
    # 2026-12-24 night (4 fault mix, the 8-seed stow), 3 of 9 answers in [0.6, 0.65) were
    # wrong (the wine glass as the mesh cup, both 100 g), none of 10 in [0.65, 0.7).
    ambiguous_confidence: float = 0.65
    presentations: int = 2  # looks at an ambiguous object held by the cup (turned a quarter each time)
    weight_candidates: int = 3  # still ambiguous: decide by weight among this many best candidates
    place_confirm_fraction: float = 0.5  # the destination's scale must gain this share of the item's mass
    recheck_gain_kg: float = 0.02  # the destination gained this much more or less than the named item: name it again
    rename_confidence: float = 0.9  # naming it again by the destination's gain overrides the tree's answer only this sure


@dataclass
class TaskContext:
    cell: Cell
    planner: PlannerLike
    clock: ClockLike
    budget_s: float
    perception: PerceptionSettings = field(default_factory=PerceptionSettings)
    motion: MotionSettings = field(default_factory=MotionSettings)
    policy: PolicySettings = field(default_factory=PolicySettings)
    recognizer: Any = None  # view_distances + temperature: ProductIndex or LearnedRecognizer (executive.recognizers)
    suction_net: Any = None  # a trained suction FCN (perception.affordance_model.SuctionNet); None: the baseline
    grasp_net: Any = None  # a trained grasp FCN (perception.affordance_model.GraspNet); None: the baseline
    masses: dict[str, float] = field(default_factory=dict)  # catalog weights, kg
    state: StateLike | None = None  # what is where; None: not tracked
    goal: GoalLike | None = None  # what the task wants; None: stow from the cell's source
    product_images: dict[str, list] = field(default_factory=dict)  # catalog images, for the target prior
    started_at: float = 0.0
    emit: Callable[..., None] = lambda kind, **data: None  # events for the trace
    tick_s: float = 0.05  # the tick period on `clock`: how far one tick lets a running action go
    tick_deadline: float | None = None  # sim: the clock time this tick ends at (the runner sets it)
    max_attempts: int | None = None  # the attempt limit (None: no limit); `attempts` counts them
    attempts: int = 0
    stop_requested: str | None = None  # why the operator asked to stop (the runner sets it)
    ending: str | None = None  # why the wind-down branch ends the task (trees/wind_down.py)
    cycles: int = 0  # attempt cycles begun (ChooseSource counts them)
    latched: str | None = None  # a protective stop the cell holds for (trees/recovery.py), until acknowledged
    acks: int = 0  # operator acknowledgements so far (the runner counts them)
    _critical: int = 0

    def motion_settings(self) -> MotionSettings:
        """`motion` completed with what the devices report: the jaws' opening is the
        gripper's stroke (asked once), never a constant."""
        gripper = self.cell.gripper
        if self.motion.jaw_stroke is None and gripper is not None:
            self.motion = replace(self.motion, jaw_stroke=gripper.stroke())
        return self.motion

    def elapsed(self) -> float:
        return self.clock.now() - self.started_at

    @contextmanager
    def critical(self) -> Iterator[None]:
        """A stretch the wind-down branch waits for rather than halts: what the cell does
        in it and what the state tracker is told must not come apart (an object let go
        and not yet tracked). Keep it short: a stop waits for it."""
        self._critical += 1
        try:
            yield
        finally:
            self._critical -= 1

    @property
    def in_critical(self) -> bool:
        return self._critical > 0
