"""One object per task kind: what it sets up, what its goal is, what its summary adds.

The runner reads straight down (build the cell, set up the task, tick, summarise) and
asks the task kind where stow and pick differ:

    setup(...)     the state tracker's starting inventory and the goal
    header()       what the trace header says of the task
    summary(...)   what summary.json adds (a pick: the order's outcome and the final
                   item location file ARC asked for)
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from executive.goals import PickGoal, StowGoal
from executive.pick_task import PickSetup, prepare_pick, write_final_locations
from executive.planner import Planner
from executive.state import UNKNOWN, StateTracker
from hal.cell import Cell
from hal.interfaces import LifecycleState

log = logging.getLogger(__name__)


@dataclass
class TaskSetup:
    """What a task starts with."""

    state: StateTracker
    goal: Any  # StowGoal or PickGoal
    initial: list[str] | None  # the objects to move, where the simulator says (None on a real cell)
    where: str  # one line for the progress output


@dataclass
class StowTask:
    """Everything from the source into storage."""

    kind: str = "stow"

    def setup(self, cell: Cell, planner: Planner, masses: dict[str, float], run_dir: Path) -> TaskSetup:
        truth, source = cell.ground_truth, cell.source()
        initial = truth.contents(source) if truth is not None else None
        # The sim's stow task says how many objects the tote holds, not which: each is
        # recognized against the whole catalog (most of it distractors). A cell without
        # a simulator starts with every catalog item listed in the source.
        listed = [UNKNOWN] * len(initial) if initial is not None else list(masses)
        state = StateTracker.for_locations(cell.locations, {source: listed}, masses)
        goal = StowGoal(source, cell.storage(), planner, state)
        return TaskSetup(state, goal, initial, f"{'?' if initial is None else len(initial)} objects in {source}")

    def header(self) -> dict[str, Any]:
        return {}

    def summary(self, state: StateTracker, cell: Cell, run_dir: Path) -> dict[str, Any]:
        return {}


@dataclass
class PickTask:
    """The ordered items from the storage bins into their boxes (ARC task files, or drawn in sim)."""

    task_file: Path | None
    seed: int
    order_items: int
    kind: str = "pick"
    pick: PickSetup | None = field(default=None, init=False)

    def setup(self, cell: Cell, planner: Planner, masses: dict[str, float], run_dir: Path) -> TaskSetup:
        pick = self.pick = prepare_pick(cell, self.task_file, run_dir, self.seed, self.order_items)
        state = StateTracker.for_locations(cell.locations, pick.initial, masses)
        goal = PickGoal(pick.targets, cell.storage(), planner, state)
        initial = [i for loc in cell.storage() for i in pick.initial.get(loc, [])]
        where = f"{len(pick.targets)} ordered items, {len(initial)} objects in {', '.join(cell.storage())}"
        return TaskSetup(state, goal, initial, where)

    def header(self) -> dict[str, Any]:
        if self.pick is None:
            return {}
        return {"task_files": str(self.pick.files), "order": self.pick.targets}

    def summary(self, state: StateTracker, cell: Cell, run_dir: Path) -> dict[str, Any]:
        """The order's outcome, and the final item location file ARC asked for."""
        pick = self.pick
        if pick is None:
            return {}
        snapshot = state.snapshot()
        delivered = sorted(item for item, box in pick.targets.items() if item in snapshot.get(box, []))
        out: dict[str, Any] = {
            "order": {"items": len(pick.targets), "delivered": len(delivered),
                      "remaining": sorted(set(pick.targets) - set(delivered)), "task_files": str(pick.files)},
        }
        truth = cell.ground_truth
        if truth is not None and truth.state is LifecycleState.ACTIVE:
            try:
                out["order"]["delivered_truth"] = sum(1 for item, box in pick.targets.items()
                                                      if item in truth.contents(box))
            except Exception as exc:
                log.warning("ground truth unavailable for the order summary: %s", exc)
        try:
            out["item_location_file"] = str(write_final_locations(pick, snapshot, cell.source(),
                                                                  run_dir / "item_location_file.json"))
        except OSError as exc:
            log.warning("final item location file not written: %s", exc)
        return out
