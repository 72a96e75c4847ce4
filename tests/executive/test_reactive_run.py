"""The reactive tree on the sim cell: a stop mid-motion, pause and resume, a budget that
runs out mid-attempt, the bound of one tick. Blob world (tests/executive/blob_world.py)."""
from __future__ import annotations

import json

import pytest

from blob_world import blob_deployment
from executive.config import DEFAULT_DEPLOYMENT, load_deployment
from executive.control import RunControl, send
from executive.runner import RunOptions, run_task
from executive.trace.model import load_trace
from hal.backends.sim import READ_SETTLE_S
from sim.world import TIME_STEP

SEED, OBJECTS = 3, 2


def run(tmp_path, run_id: str, **options):
    deployment = load_deployment(blob_deployment(DEFAULT_DEPLOYMENT, tmp_path))
    return run_task(deployment, RunOptions(seed=SEED, objects=OBJECTS, runs_dir=tmp_path / "runs", run_id=run_id,
                                           **options), lambda line: None)


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    """The run every other one is compared with: uninterrupted."""
    tmp = tmp_path_factory.mktemp("plain")
    summary = run(tmp, "plain")
    assert summary["status"] == "finished: source is empty" and summary["state_matches_truth"], summary
    return summary, load_trace(tmp / "runs" / "plain" / "trace.jsonl")


def events(trace, kind):
    return [e for e in trace.events if e["type"] == kind]


class StopWhileCarrying(RunControl):
    """Asks for a stop a few ticks after the first object is lifted (while it is carried),
    through the run's control file, as `pickfirst control RUN stop` does."""

    def __init__(self, run_dir, after_ticks: int = 6) -> None:
        super().__init__(run_dir)
        self.run_dir, self.countdown = run_dir, None
        self.after_ticks = after_ticks

    def observe(self, kind, data):
        if kind == "attempt" and data["success"] and self.countdown is None:
            self.countdown = self.after_ticks

    def poll(self):
        if self.countdown is not None:
            self.countdown -= 1
            if self.countdown == 0:
                send(self.run_dir, "stop")
        return super().poll()


def test_a_stop_mid_motion_halts_within_a_tick_puts_the_object_back_and_keeps_the_state_true(tmp_path):
    run_dir = tmp_path / "runs" / "stop"
    summary = run(tmp_path, "stop", control=StopWhileCarrying(run_dir))
    assert summary["status"] == "stopped: operator stop (control file)"
    assert summary["state_matches_truth"] is True and summary["objects_stowed"] == 0
    trace = load_trace(run_dir / "trace.jsonl")
    asked = events(trace, "operator")[0]
    halted = events(trace, "halted")
    # the tick that saw the request halted the carry: the arm stopped mid-motion within one tick
    assert halted and halted[0]["tick"] == asked["tick"] and halted[0]["action"] == "arm.move_to"
    put_back = events(trace, "put_back")
    assert put_back and put_back[0]["location"] == "tote" and put_back[0]["tick"] > asked["tick"]
    assert trace.end["status"] == summary["status"]


class PauseAWhile(RunControl):
    def __init__(self, at_tick: int, polls: int) -> None:
        super().__init__(None)
        self.at, self.polls, self.seen, self.paused_polls = at_tick, polls, 0, 0

    def poll(self):
        if self.paused:
            self.paused_polls += 1
            if self.paused_polls >= self.polls:
                self.paused = False
                return "resume"
            return None
        self.seen += 1
        if self.seen == self.at:
            self.paused = True
            return "pause"
        return None


def test_pause_then_resume_finishes_as_the_uninterrupted_run(tmp_path, plain):
    control = PauseAWhile(at_tick=120, polls=10)
    summary = run(tmp_path, "paused", control=control)
    assert control.paused_polls == 10
    first, _ = plain
    for key in ("status", "placed", "attempts", "successes", "sim_s", "state", "state_matches_truth", "ticks"):
        assert summary[key] == first[key], key
    trace = load_trace(tmp_path / "runs" / "paused" / "trace.jsonl")
    assert [e["command"] for e in events(trace, "operator")] == ["pause", "resume"]


def test_a_budget_that_runs_out_while_an_object_is_held_ends_safely(tmp_path, plain):
    _, trace = plain
    lifted = events(trace, "attempt")
    lifted = next(e for e in lifted if e["success"])
    placed = events(trace, "place")[0]
    clock = {t.tick: t.clock for t in trace.ticks}
    start = trace.ticks[0].clock
    # while it is carried to the recognition station, well before it is placed
    budget = clock[lifted["tick"]] + 0.25 * (clock[placed["tick"]] - clock[lifted["tick"]]) - start
    summary = run(tmp_path, "budget", budget_s=budget)
    assert summary["status"].startswith("finished: budget spent")
    assert summary["state_matches_truth"] is True and summary["objects_stowed"] == 0
    short = load_trace(tmp_path / "runs" / "budget" / "trace.jsonl")
    assert events(short, "halted") and events(short, "put_back")[0]["reason"].startswith("budget spent")


def test_one_tick_moves_the_cell_by_at_most_one_tick_period_and_a_reading(plain):
    summary, trace = plain
    tick_s = 0.05
    clocks = [t.clock for t in trace.ticks]
    steps = [b - a for a, b in zip(clocks, clocks[1:])]
    assert max(steps) <= tick_s + READ_SETTLE_S + 2 * TIME_STEP + 1e-9
    # and the runner keeps the rate: most ticks are exactly one period apart
    assert sum(1 for s in steps if abs(s - tick_s) < 1e-6) > 0.8 * len(steps)
    assert summary["ticks"] == len(trace.ticks)


def test_control_refuses_a_folder_that_is_not_a_running_run(tmp_path, plain, capsys):
    from executive.cli import main

    assert main(["control", str(tmp_path), "stop"]) == 2
    assert "not a run directory" in capsys.readouterr().err
    assert main(["control", plain[0]["run_dir"], "pause"]) == 2  # it has ended
    assert "has ended" in capsys.readouterr().err
    assert not (tmp_path / "control").exists()


FAULTS = """
[[faults]]
device = "arm"
operation = "guarded_move"
error = "disconnected"
at = [3]

[[faults]]
device = "tote_cam_0"
operation = "capture"
error = "disconnected"
at = [2]

[[faults]]
device = "tote_scale"
operation = "reading"
error = "timeout"
at = [4]
"""


def test_faults_while_actions_run_are_recovered_and_the_trace_shows_the_failed_branch(tmp_path):
    """A socket dropped mid-motion (the arm's 3rd guarded move fails on its first poll),
    a camera that disconnects, a scale that goes silent: each is recovered, the task
    finishes with the tracker true."""
    deployment = blob_deployment(DEFAULT_DEPLOYMENT, tmp_path, extra=FAULTS)
    summary = run_task(load_deployment(deployment), RunOptions(seed=SEED, objects=OBJECTS, runs_dir=tmp_path / "runs",
                                                              run_id="faults"), lambda line: None)
    assert summary["status"] == "finished: source is empty" and summary["state_matches_truth"] is True
    assert summary["faults_injected"] == 3 and summary["faults"] == 3 and summary["recoveries"] == 3
    trace = load_trace(tmp_path / "runs" / "faults")
    faults = {e["device"]: e for e in events(trace, "fault")}
    assert set(faults) == {"arm", "tote_cam_0", "tote_scale"}
    assert faults["tote_cam_0"].get("degraded") and faults["tote_scale"].get("degraded")  # the attempt went on
    # the arm fault came while the motion ran: its action is recorded as failed, and in that
    # tick the attempt branch failed, then the recovery subtree brought the arm back
    arm = faults["arm"]
    moves = [e for e in events(trace, "hal") if e["device"] == "arm" and e["operation"] == "guarded_move"]
    assert moves[2]["action"] == "failed" and moves[2]["error"] == "DeviceDisconnected"
    names = {n.name: n.id for n in trace.nodes}
    tick = trace.ticks[trace.index_of_tick(arm["tick"])]
    assert tick.visits[names["attempt"]].status == "FAILURE"
    recovered = next(e for e in events(trace, "recovery") if e["device"] == "arm")
    assert recovered["ok"] and recovered["tick"] >= arm["tick"]


def test_the_run_gives_up_when_a_device_stays_down_and_says_which():
    import py_trees
    from py_trees.common import Status

    from executive.clock import ManualClock
    from executive.runner import RunStats, _tick_until_done
    from trees.base import TaskBehaviour
    from trees.context import TaskContext

    class CannotReconnect(TaskBehaviour):
        def step(self):
            self.task.emit("recovery", device="tote_cam_0", ok=False, tries=3, error="no answer")
            return Status.FAILURE

    stats = RunStats()
    clock = ManualClock()
    task = TaskContext(cell=None, planner=None, clock=clock, budget_s=100.0)  # type: ignore[arg-type]
    task.emit = lambda kind, **data: stats.on_event(kind, data)
    tree = py_trees.trees.BehaviourTree(CannotReconnect("recover"))
    tree.setup(task=task)
    ended = _tick_until_done(tree, stats, lambda line: None, clock, task,
                             lambda t: clock.advance(max(0.0, t - clock.now())), RunControl(None), task.emit)
    assert ended == "stopped: tote_cam_0 still down after 3 recoveries in a row (no answer)"
    assert tree.count == 3
