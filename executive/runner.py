"""Run a task: build the cell from a deployment, tick the tree, write the run directory.

    runs/<id>/trace.jsonl   the tick trace (executive/trace/recorder.py, docs/trace-format.md)
    runs/<id>/artifacts/    pictures the trace refers to (heightmaps, recognition crops)
    runs/<id>/summary.json  what happened, in numbers
    runs/<id>/trace.html    the trace viewer, with `RunOptions.html` (`pickfirst run --html`)
    runs/<id>/task/         pick task drawn in sim: its item location and order files
    runs/<id>/item_location_file.json   pick task: where everything is at the end (ARC)

The cell is always closed, and the summary written, however the run ends (finished,
budget, attempts exhausted, an operator stop, an exception): nothing is lost on a fault.

The tree is ticked at a fixed rate, every `[run] tick_s` seconds of the run's clock:
on a wall clock the runner sleeps until the next tick is due; on the simulator's clock
a tick whose action ran has moved the world by that much already, and the runner steps
the world for what is left of the period (perception's computation takes no simulated
time of its own). Between ticks the runner reads the operator's control file and
signals (executive/control.py).
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import errno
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
from executive.control import RunControl
from executive.planner import Planner
from executive.affordance_nets import build_affordance_net
from executive.recognizers import build_recognizer
from executive.state import UNKNOWN, StateTracker, matches_truth
from executive.task_kinds import PickTask, StowTask
from executive.trace import TraceRecorder
from hal.cell import Cell
from hal.faults import FaultRecord, inject
from hal.interfaces import LifecycleState
from perception.errors import PerceptionInputError
from trees.base import clear_task_blackboard
from trees.context import PerceptionSettings, TaskContext
from trees.tasks import TREES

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
    control: RunControl | None = None  # operator control (default: the run's control file and signals)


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
    refused: Counter = field(default_factory=Counter)  # motions the safety layer refused, by operation
    failed_recoveries_in_a_row: int = 0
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
        elif kind == "refused":
            self.refused[str(data.get("operation"))] += 1
        elif kind == "fault":
            self.faults += 1
        elif kind == "recovery":
            if data.get("ok"):
                self.recoveries += 1
                self.failed_recoveries_in_a_row = 0
            else:
                self.recoveries_failed += 1
                self.failed_recoveries_in_a_row += 1
        self.last[kind] = data


def new_run_id() -> str:
    return _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")[:-3]


def make_run_dir(runs_dir: Path, run_id: str | None) -> tuple[str, Path]:
    """Create the run's directory; returns (run id, directory). A generated id (the
    millisecond it was made) that another run already took gets a suffix, `-2`, `-3`...:
    two runs of a batch started together into one runs directory got the same id, and the
    second stopped with "File exists". An id the user gave that exists is an error."""
    base = run_id or new_run_id()
    for n in range(1, 100):
        candidate = base if n == 1 else f"{base}-{n}"
        run_dir = runs_dir / candidate
        try:
            run_dir.mkdir(parents=True, exist_ok=False)
            return candidate, run_dir
        except FileExistsError:
            if run_id is not None:
                raise
    raise FileExistsError(errno.EEXIST, "it and its -2 to -99 all exist", str(runs_dir / base))


def _progress(stream: TextIO) -> Callable[[str], None]:
    def say(line: str) -> None:
        print(line, file=stream, flush=True)
    return say


def run_task(deployment: Deployment, options: RunOptions, say: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the task of `options.task` (stow by default) to the end; returns the summary
    (also written to summary.json)."""
    if options.task not in TREES:
        raise ValueError(f"unknown task {options.task!r}; tasks are {sorted(TREES)}")
    say = say or _progress(sys.stderr)
    wall_start = time.monotonic()
    overrides = {"seed": options.seed, "objects": options.objects}
    budget = options.budget_s if options.budget_s is not None else deployment.run.budget_s
    cell = build_cell(deployment, overrides)  # a deployment problem found here leaves no run directory
    injected = [inject(cell.devices[spec.device], spec) for spec in deployment.faults]
    try:
        run_id, run_dir = make_run_dir(Path(options.runs_dir), options.run_id)
    except OSError as exc:
        cell.close()
        raise ConfigError(Path(options.runs_dir), "--runs-dir",
                          f"cannot create the run directory {exc.filename}: {exc.strerror or exc}") from exc
    summary: dict[str, Any] = {"run_id": run_id, "deployment": str(deployment.path), "task": options.task,
                               "status": "error"}
    recorder = None
    tree: py_trees.trees.BehaviourTree | None = None
    control = options.control if options.control is not None else RunControl(run_dir)
    initial: list[str] | None = None
    state: StateTracker | None = None
    kind = _task_kind(deployment, options)
    stats = RunStats()
    try:
        cell.start()
        truth = cell.ground_truth
        clock = _task_clock(deployment, cell)
        items = cell.catalog.items()
        planner = Planner(deployment.planner, clock)
        masses = {it.name: it.mass for it in items}
        setup = kind.setup(cell, planner, masses, run_dir)
        state, goal, initial, where = setup.state, setup.goal, setup.initial, setup.where
        nets = _affordance_nets(deployment)
        task = TaskContext(
            cell=cell.without_ground_truth(), planner=planner, clock=clock, budget_s=budget,
            perception=_perception_settings(deployment),
            recognizer=_recognizer(deployment, items),
            suction_net=nets[0], grasp_net=nets[1],
            masses=masses, state=state, started_at=clock.now(), goal=goal,
            product_images={it.name: list(it.images) for it in items},
            tick_s=deployment.run.tick_s, max_attempts=deployment.run.max_attempts, policy=deployment.policy,
            motion=deployment.motion,
        )
        clear_task_blackboard()
        tree = py_trees.trees.BehaviourTree(TREES[options.task]())
        header = {"deployment": {"path": str(deployment.path), "name": deployment.name},
                  "task": {"kind": options.task, "budget_s": budget, "seed": options.seed, "objects": options.objects},
                  "run_id": run_id,
                  "recognizer": {"kind": deployment.perception.recognizer,
                                 "model": deployment.perception.recognition_model or None,
                                 "colour_fusion": bool(getattr(task.recognizer, "fuses_colour", False))},
                  "affordances": {kind: {"kind": getattr(deployment.perception, kind),
                                         "model": getattr(deployment.perception, f"{kind}_model") or None}
                                  for kind in ("suction", "grasp")}}
        header["task"].update(kind.header())
        recorder = TraceRecorder(run_dir / "trace.jsonl", tree, header, clock, artifacts=True,
                                 attempt=lambda: task.cycles)
        task.cell = recorder.trace_devices(task.cell)  # every HAL call of the tree becomes a trace event

        def emit(kind: str, **data: Any) -> None:
            if kind == "recognition" and truth is not None:
                data["truth"] = truth.held_object()
            stats.on_event(kind, data)
            recorder.event(kind, **data)
            control.observe(kind, data)

        task.emit = emit
        tree.setup(task=task)
        say(f"pickfirst: {options.task} run {run_id}: {len(items)} catalog items, {where}, budget {budget:.0f} s")
        say(f"pickfirst: Ctrl-C or `pickfirst control {run_dir} stop` stops gracefully (what is held is put back); "
            f"a second Ctrl-C stops at once")
        control.install_signals()
        reason = _tick_until_done(tree, stats, say, clock, task, _pacer(cell, clock), control, emit)
        summary["status"] = reason
    except KeyboardInterrupt:
        summary["status"] = "interrupted"
        summary["interrupted"] = ("stopped at once (a second Ctrl-C): the running action was not finished; "
                                  "an object in the tool stays there and the tracker does not know where it is")
        raise
    except ConfigError:
        if tree is None or tree.count == 0:  # bad input found before anything moved: leave no run directory
            _discard(run_dir, cell, recorder)
        raise
    except BaseException as exc:
        exc.run_dir = str(run_dir)  # type: ignore[attr-defined]  (the CLI says where the run's records are)
        raise
    finally:
        control.restore_signals()
        if run_dir.exists():  # not discarded (a bad input before the first tick leaves nothing)
            summary["ticks"] = tree.count if tree is not None else 0
            summary.update(_summarise(cell, stats, wall_start, initial, state, injected))
            if state is not None:
                summary.update(kind.summary(state, cell, run_dir))
            _close_run(cell, recorder, summary, run_dir, options.html)
    summary["run_dir"] = str(run_dir)
    return summary


def _close_run(cell: Cell, recorder, summary: dict[str, Any], run_dir: Path, html) -> None:
    """Close the cell and the trace, write the viewer and the summary, whatever fails."""
    try:
        _close(cell, recorder, summary["status"])
    finally:
        try:
            if html and recorder is not None:
                viewer = _write_viewer(run_dir, html)
                if viewer is not None:
                    summary["html"] = str(viewer)
        finally:
            (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")


def _close(cell: Cell, recorder, status: str) -> None:
    """Close the cell, then the trace with its `end` record, whatever fails."""
    try:
        cell.close()
    finally:
        if recorder is not None:
            recorder.close(status)


def _task_kind(deployment: Deployment, options: RunOptions) -> StowTask | PickTask:
    if options.task == "pick":
        seed = options.seed if options.seed is not None else int(deployment.sections.get("sim", {}).get("seed", 0))
        return PickTask(options.task_file, seed, options.order_items)
    return StowTask()


def _discard(run_dir: Path, cell: Cell, recorder) -> None:
    """Close what a run opened and remove its directory (nothing in it is worth keeping)."""
    import shutil

    try:
        _close(cell, recorder, "error")
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)


def _write_viewer(run_dir: Path, html: Path | bool) -> Path | None:
    from executive.trace.html import write_html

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
        return build_recognizer(deployment.perception, [(it.name, it.images) for it in items],
                                deployment.perception.device)
    except PerceptionInputError as exc:  # a model file that is not what the deployment says
        raise ConfigError(deployment.path, "perception.recognition_model", str(exc)) from exc


def _affordance_nets(deployment: Deployment) -> tuple[Any, Any]:
    nets = []
    for kind in ("suction", "grasp"):
        try:
            nets.append(build_affordance_net(deployment.perception, kind))
        except ValueError as exc:  # a model file of the wrong kind, unreadable, or a device not here
            raise ConfigError(deployment.path, f"perception.{kind}_model", str(exc)) from exc
    return nets[0], nets[1]


def _task_clock(deployment: Deployment, cell: Cell) -> Clock:
    if deployment.run.clock == "sim":
        truth = cell.ground_truth
        if truth is None:
            raise RuntimeError("run.clock = 'sim' needs a ground_truth device (the simulator)")
        return SourceClock(truth.sim_time)
    return WallClock()


STALL_CYCLES = 3  # attempt cycles in a row without a pick attempt or a fault: nothing left to offer
GIVE_UP_RECOVERIES = 3  # recoveries in a row that failed (each with its backoff): the device is down


def _pacer(cell: Cell, clock: Clock) -> Callable[[float], None]:
    """Waits until the run's clock reads `t`: the simulator's clock (`_task_clock`) is
    stepped there, the wall clock slept to."""
    wait = cell.ground_truth.let_time_pass if _simulated(clock) else time.sleep  # type: ignore[union-attr]

    def until(t: float) -> None:
        behind = t - clock.now()
        if behind > 0:
            wait(behind)
    return until


def _simulated(clock: Clock) -> bool:
    """The run's clock is the simulator's (`_task_clock` reads it from the ground truth)."""
    return isinstance(clock, SourceClock)


def _tick_until_done(tree: py_trees.trees.BehaviourTree, stats: RunStats, say: Callable[[str], None],
                     clock: Clock, task: TaskContext, pace: Callable[[float], None], control: RunControl,
                     emit: Callable[..., None]) -> str:
    idle = 0
    simulated = _simulated(clock)
    mark: tuple[int, int, int] | None = None  # (cycles, attempts, faults) when the current cycle began
    shown: dict[str, Any] = {}
    next_tick = clock.now()
    while True:
        if control.poll() is not None or (control.stop and not task.stop_requested):
            _obey(control, task, say, emit)
        if control.paused and not task.stop_requested:
            time.sleep(0.05)  # wall time: an operator's pause; the simulator does not move
            next_tick = clock.now()
            continue
        next_tick += task.tick_s
        if simulated:
            task.tick_deadline = next_tick  # actions of this tick may run up to here
        tree.tick()
        root = tree.root
        if root.status is Status.SUCCESS:
            if task.ending:
                head = "finished" if task.ending.startswith("budget") else "stopped"
                return f"{head}: {task.ending}"
            finished = next((c for c in root.children if c.status is Status.SUCCESS), None)
            return "finished: " + (finished.feedback_message if finished is not None else "done")
        _report(tree, stats, say, task, shown)
        if stats.failed_recoveries_in_a_row >= GIVE_UP_RECOVERIES:
            down = stats.last["recovery"]
            return (f"stopped: {down['device']} still down after {stats.failed_recoveries_in_a_row} recoveries "
                    f"in a row ({down.get('error', '')})")
        attempts = sum(stats.attempts.values())
        if task.cycles != (mark[0] if mark else 0):
            if mark is not None:
                idle = idle + 1 if (attempts, stats.faults) == mark[1:] else 0
            mark = (task.cycles, attempts, stats.faults)
            if idle >= STALL_CYCLES:
                return f"stopped: nothing to try in {idle} attempt cycles in a row"
        pace(next_tick)
        now = clock.now()
        if now > next_tick + task.tick_s:  # the tick overran its period: start the next at once
            next_tick = now


def _obey(control: RunControl, task: TaskContext, say: Callable[[str], None], emit: Callable[..., None]) -> None:
    if control.acks != task.acks:
        task.acks = control.acks
        say("pickfirst: acknowledged" + ("" if task.latched else " (nothing was latched)"))
        emit("operator", command="ack", source="control file", latched=task.latched)
    elif control.stop and not task.stop_requested:
        task.stop_requested = control.stop
        say(f"pickfirst: stopping ({control.stop}): finishing safely, putting back what is held")
        emit("operator", command="stop", source=control.stop)
    else:
        say(f"pickfirst: {'paused' if control.paused else 'resumed'}")
        emit("operator", command="pause" if control.paused else "resume", source="control file")


def _report(tree: py_trees.trees.BehaviourTree, stats: RunStats, say: Callable[[str], None], task: TaskContext,
            shown: dict[str, Any]) -> None:
    """A progress line when something happened: a placement, a failed attempt cycle, a recovery."""
    root = tree.root
    line = ""
    placed, recovery = stats.last.get("place"), stats.last.get("recovery")
    if placed is not None and shown.get("place") is not placed:
        shown["place"] = placed
        line = f"last: {placed['name'] or 'unknown'} -> {placed['bin']}"
    elif recovery is not None and shown.get("recovery") is not recovery:
        shown["recovery"] = recovery
        line = f"recovery of {recovery['device']}: {'ok' if recovery.get('ok') else 'failed'}"
    elif root.status is Status.FAILURE:
        failed = next((n for n in reversed(list(root.iterate())) if n.status is Status.FAILURE
                       and n.feedback_message), None)
        if failed is not None:
            line = f"failed at {failed.name}: {failed.feedback_message}"
    if line:
        attempts = sum(stats.attempts.values())
        say(f"[tick {tree.count:5d}] t={task.elapsed():6.1f} s  attempts {attempts:3d}  placed {stats.placed:3d}  {line}")


def _summarise(cell: Cell, stats: RunStats, wall_start: float, initial: list[str] | None,
               state: StateTracker | None, injected: list[FaultRecord]) -> dict[str, Any]:
    truth = cell.ground_truth
    out: dict[str, Any] = {
        "attempts": dict(stats.attempts),
        "successes": dict(stats.successes),
        "attempts_total": sum(stats.attempts.values()),
        "rejected": dict(stats.rejected),
        "refused": dict(stats.refused),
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
                snapshot = out["state"]
                out["state_matches_truth"] = matches_truth(snapshot, actual)
                out["unidentified"] = sum(items.count(UNKNOWN) for items in snapshot.values())
                if not out["state_matches_truth"]:  # say where the simulator has things, to see what went wrong
                    out["truth"] = actual
                    tracked = {item for items in snapshot.values() for item in items}
                    out["lost"] = sorted(tracked - {item for items in actual.values() for item in items})
        except Exception as exc:  # the summary is written even when the simulator is gone
            log.warning("ground truth unavailable for the summary: %s", exc)
    attempts = out["attempts_total"]
    out["success_rate"] = round(out["successes_total"] / attempts, 4) if attempts else None
    return out
