"""Run a task: build the cell from a deployment, tick the tree, write the run directory.

    runs/<id>/trace.jsonl   the tick trace (executive/trace.py, docs/trace-format.md)
    runs/<id>/artifacts/    pictures the trace refers to (heightmaps, recognition crops)
    runs/<id>/summary.json  what happened, in numbers
    runs/<id>/trace.html    the trace viewer, with `RunOptions.html` (`pickfirst run --html`)
    runs/<id>/task/         pick task drawn in sim: its item location and order files
    runs/<id>/item_location_file.json   pick task: where everything is at the end (ARC)

The cell is always closed, and the summary written, however the run ends (finished,
budget, attempts exhausted, an exception): nothing is lost on a fault.
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import logging
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, TextIO

import py_trees
from py_trees.common import Status

from executive.cell_builder import build_cell
from executive.clock import Clock, SourceClock, WallClock
from executive.config import ConfigError, Deployment
from executive.goals import PickGoal, StowGoal
from executive.pick_task import PickSetup, prepare_pick, write_final_locations
from executive.planner import Planner
from executive.recognizers import build_recognizer
from executive.state import UNKNOWN, StateTracker
from executive.trace import TraceRecorder
from hal.cell import Cell
from hal.faults import FaultRecord, inject
from hal.interfaces import LifecycleState
from perception.errors import PerceptionInputError
from trees.base import clear_task_blackboard
from trees.context import PerceptionSettings, TaskContext
from trees.stow import TREES

log = logging.getLogger(__name__)


@dataclass
class RunOptions:
    seed: int | None = None
    objects: int | None = None
    budget_s: float | None = None
    runs_dir: Path = Path("runs")
    run_id: str | None = None
    html: Path | bool | None = None  # True: runs/<id>/trace.html; a path: there; None/False: no viewer
    task: str = "stow"  # "stow" or "pick"
    task_file: Path | None = None  # pick: ARC task files (a directory or a combined JSON file)
    order_items: int = 5  # pick in sim without a task file: items in the drawn order


@dataclass
class RunStats:
    """Counts kept while the tree runs, from the events behaviours emit."""

    attempts: Counter = field(default_factory=Counter)
    successes: Counter = field(default_factory=Counter)
    recognitions: int = 0
    recognition_correct: int = 0
    placed: int = 0
    faults: int = 0
    recoveries: int = 0
    recoveries_failed: int = 0
    rejected: Counter = field(default_factory=Counter)  # proposals given up before trying, by reason
    dropped: int = 0  # objects lost from the tool in transfer
    last: dict[str, Any] = field(default_factory=dict)

    def on_event(self, kind: str, data: dict[str, Any]) -> None:
        if kind == "attempt":
            self.attempts[data["primitive"]] += 1
            if data["success"]:
                self.successes[data["primitive"]] += 1
        elif kind == "recognition":
            self.recognitions += 1
            if data.get("truth") is not None and data.get("name") == data["truth"]:
                self.recognition_correct += 1
        elif kind == "place":
            self.placed += 1
        elif kind == "dropped":
            self.dropped += 1
        elif kind == "rejected":
            self.rejected["unsafe" if str(data.get("reason", "")).startswith("unsafe") else
                          str(data.get("reason"))] += 1
        elif kind == "fault":
            self.faults += 1
        elif kind == "recovery":
            if data.get("ok"):
                self.recoveries += 1
            else:
                self.recoveries_failed += 1
        self.last[kind] = data


def new_run_id() -> str:
    return _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")[:-3]


def _progress(stream: TextIO) -> Callable[[str], None]:
    def say(line: str) -> None:
        print(line, file=stream, flush=True)
    return say


def run_stow(deployment: Deployment, options: RunOptions, say: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the task of `options.task` (stow by default) to the end; returns the summary
    (also written to summary.json)."""
    if options.task not in TREES:
        raise ValueError(f"unknown task {options.task!r}; tasks are {sorted(TREES)}")
    say = say or _progress(sys.stderr)
    run_id = options.run_id or new_run_id()
    run_dir = Path(options.runs_dir) / run_id
    wall_start = time.monotonic()
    overrides = {"seed": options.seed, "objects": options.objects}
    budget = options.budget_s if options.budget_s is not None else deployment.run.budget_s
    cell = build_cell(deployment, overrides)  # a deployment problem found here leaves no run directory
    injected = [inject(cell.devices[spec.device], spec) for spec in deployment.faults]
    try:
        run_dir.mkdir(parents=True, exist_ok=False)
    except OSError:
        cell.close()
        raise
    summary: dict[str, Any] = {"run_id": run_id, "deployment": str(deployment.path), "task": options.task,
                               "status": "error"}
    recorder = None
    initial: list[str] | None = None
    state: StateTracker | None = None
    pick: PickSetup | None = None
    stats = RunStats()
    try:
        cell.start()
        truth = cell.ground_truth
        clock = _task_clock(deployment, cell)
        source = cell.source()
        items = cell.catalog.items()
        planner = Planner(deployment.planner, clock)
        masses = {it.name: it.mass for it in items}
        if options.task == "pick":
            seed = options.seed if options.seed is not None else int(deployment.sections.get("sim", {}).get("seed", 0))
            pick = prepare_pick(cell, options.task_file, run_dir, seed, options.order_items)
            state = StateTracker.for_locations(cell.locations, pick.initial, masses)
            goal: Any = PickGoal(pick.targets, cell.storage(), planner, state)
            initial = [i for loc in cell.storage() for i in pick.initial.get(loc, [])]
            where = f"{len(pick.targets)} ordered items, {len(initial)} objects in {', '.join(cell.storage())}"
        else:
            initial = truth.contents(source) if truth is not None else None
            # The sim's stow task says how many objects the tote holds, not which: each is
            # recognized against the whole catalog (most of it distractors). A cell without
            # a simulator starts with every catalog item listed in the source.
            listed = [UNKNOWN] * len(initial) if initial is not None else list(masses)
            state = StateTracker.for_locations(cell.locations, {source: listed}, masses)
            goal = StowGoal(source, cell.storage(), planner, state)
            where = f"{'?' if initial is None else len(initial)} objects in {source}"
        task = TaskContext(
            cell=cell.without_ground_truth(), planner=planner, clock=clock, budget_s=budget,
            perception=_perception_settings(deployment),
            recognizer=_recognizer(deployment, items),
            masses=masses, state=state, started_at=clock.now(), goal=goal,
            product_images={it.name: list(it.images) for it in items},
        )
        clear_task_blackboard()
        tree = py_trees.trees.BehaviourTree(TREES[options.task]())
        header = {"deployment": {"path": str(deployment.path), "name": deployment.name},
                  "task": {"kind": options.task, "budget_s": budget, "seed": options.seed, "objects": options.objects},
                  "run_id": run_id,
                  "recognizer": {"kind": deployment.perception.recognizer,
                                 "model": deployment.perception.recognition_model or None}}
        if pick is not None:
            header["task"].update(task_files=str(pick.files), order=pick.targets)
        recorder = TraceRecorder(run_dir / "trace.jsonl", tree, header, clock, artifacts=True)
        task.cell = recorder.trace_devices(task.cell)  # every HAL call of the tree becomes a trace event

        def emit(kind: str, **data: Any) -> None:
            if kind == "recognition" and truth is not None:
                data["truth"] = truth.held_object()
            stats.on_event(kind, data)
            recorder.event(kind, **data)

        task.emit = emit
        tree.setup(task=task)
        say(f"pickfirst: {options.task} run {run_id}: {len(items)} catalog items, {where}, budget {budget:.0f} s")
        reason = _tick_until_done(tree, deployment.run.max_attempts, stats, say, clock, task)
        summary["status"] = reason
    except KeyboardInterrupt:
        summary["status"] = "interrupted"
        raise
    finally:
        summary.update(_summarise(cell, stats, wall_start, initial, state, injected))
        if pick is not None and state is not None:
            summary.update(_summarise_pick(pick, state, cell, run_dir))
        try:
            cell.close()
        finally:
            if recorder is not None:
                recorder.close(summary["status"])
            try:
                if options.html and recorder is not None:
                    viewer = _write_viewer(run_dir, options.html)
                    if viewer is not None:
                        summary["html"] = str(viewer)
            finally:
                (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    summary["run_dir"] = str(run_dir)
    return summary


def _write_viewer(run_dir: Path, html: Path | bool) -> Path | None:
    from executive.trace_html import write_html

    out = run_dir / "trace.html" if html is True else Path(html)
    try:
        write_html(run_dir / "trace.jsonl", out)
    except Exception as exc:  # the run itself is done and saved; say why there is no viewer
        log.warning("trace viewer not written: %s", exc)
        return None
    return out


def _perception_settings(deployment: Deployment) -> PerceptionSettings:
    """The tree's perception settings: the deployment's, less what only the runner uses (the recognizer)."""
    names = {f.name for f in dataclasses.fields(PerceptionSettings)}
    return PerceptionSettings(**{k: v for k, v in deployment.perception.__dict__.items() if k in names})


def _recognizer(deployment: Deployment, items) -> Any:
    try:
        return build_recognizer(deployment.perception, [(it.name, it.images) for it in items])
    except PerceptionInputError as exc:  # a model file that is not what the deployment says
        raise ConfigError(deployment.path, "perception.recognition_model", str(exc)) from exc


def _task_clock(deployment: Deployment, cell: Cell) -> Clock:
    if deployment.run.clock == "sim":
        truth = cell.ground_truth
        if truth is None:
            raise RuntimeError("run.clock = 'sim' needs a ground_truth device (the simulator)")
        return SourceClock(truth.sim_time)
    return WallClock()


STALL_TICKS = 3  # ticks in a row without a pick attempt: nothing left that perception can offer


def _tick_until_done(tree: py_trees.trees.BehaviourTree, max_attempts: int, stats: RunStats,
                     say: Callable[[str], None], clock: Clock, task: TaskContext) -> str:
    idle = 0
    while True:
        attempts_before = sum(stats.attempts.values())
        tree.tick()
        root = tree.root
        if root.status is Status.SUCCESS:
            finished = next((c for c in root.children if c.status is Status.SUCCESS), None)
            return "finished: " + (finished.feedback_message if finished is not None else "done")
        placed = stats.last.get("place")
        attempts = sum(stats.attempts.values())
        line = f"[tick {tree.count:3d}] t={task.elapsed():6.1f} s  attempts {attempts:3d}  placed {stats.placed:3d}"
        if placed is not None and stats.last.get("_shown") is not placed:
            stats.last["_shown"] = placed
            line += f"  last: {placed['name'] or 'unknown'} -> {placed['bin']}"
        else:
            failed = next((n for n in reversed(list(root.iterate())) if n.status is Status.FAILURE
                           and n.feedback_message), None)
            if failed is not None:
                line += f"  failed at {failed.name}: {failed.feedback_message}"
        say(line)
        if attempts >= max_attempts:
            return f"stopped: {attempts} attempts (run.max_attempts)"
        idle = idle + 1 if attempts == attempts_before else 0
        if idle >= STALL_TICKS:
            return f"stopped: nothing to try in {idle} ticks in a row"


def _summarise(cell: Cell, stats: RunStats, wall_start: float, initial: list[str] | None,
               state: StateTracker | None, injected: list[FaultRecord]) -> dict[str, Any]:
    truth = cell.ground_truth
    out: dict[str, Any] = {
        "attempts": dict(stats.attempts),
        "successes": dict(stats.successes),
        "attempts_total": sum(stats.attempts.values()),
        "rejected": dict(stats.rejected),
        "dropped": stats.dropped,
        "successes_total": sum(stats.successes.values()),
        "placed": stats.placed,
        "recognitions": stats.recognitions,
        "recognition_correct": stats.recognition_correct if truth is not None else None,
        "faults": stats.faults,
        "faults_injected": sum(r.injected for r in injected),
        "recoveries": stats.recoveries,
        "recoveries_failed": stats.recoveries_failed,
        "state": None if state is None else state.snapshot(),
        "state_discrepancies": None if state is None else len(state.discrepancies),
        "state_matches_truth": None,
        "wall_s": round(time.monotonic() - wall_start, 3),
        "sim_s": None,
        "objects_total": None if initial is None else len(initial),
        "objects_stowed": None,
        "remaining": None,
    }
    if truth is not None and truth.state is LifecycleState.ACTIVE:
        try:
            out["sim_s"] = round(truth.sim_time(), 3)
            out["objects_stowed"] = sum(len(truth.contents(name)) for name in cell.storage())
            out["remaining"] = truth.contents(cell.source())
            if state is not None:
                actual = {name: sorted(truth.contents(name)) for name in cell.locations}
                out["state_matches_truth"] = state.snapshot() == actual
                if not out["state_matches_truth"]:  # say where the simulator has things, to see what went wrong
                    out["truth"] = actual
                    tracked = {item for items in state.snapshot().values() for item in items}
                    out["lost"] = sorted(tracked - {item for items in actual.values() for item in items})
        except Exception as exc:  # the summary is written even when the simulator is gone
            log.warning("ground truth unavailable for the summary: %s", exc)
    attempts = out["attempts_total"]
    out["success_rate"] = round(out["successes_total"] / attempts, 4) if attempts else None
    return out


def _summarise_pick(pick: PickSetup, state: StateTracker, cell: Cell, run_dir: Path) -> dict[str, Any]:
    """The order's outcome, and the final item location file ARC asked for."""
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
