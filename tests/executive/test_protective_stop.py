"""A motion fault the ABB driver attributes to a collision or an e-stop latches the cell:
nothing moves until an operator acknowledges it (`pickfirst control RUN_DIR ack`), through
the real driver and its emulated controller."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

import executive.runner as runner
from executive.config import load_deployment
from executive.control import RunControl, send
from executive.runner import RunOptions, run_task
from executive.trace.model import load_trace
from hal.backends.emulation import running

from blob_world import blob_deployment

ROOT = Path(__file__).resolve().parents[2]
EMULATED = ROOT / "deployments" / "emulated.toml"
MOVE_L = 1


@pytest.fixture
def emulators(monkeypatch):
    """The emulators of the next run, once its cell is built (the test reaches into the
    emulated controller, as a person would pull the e-stop; the tree never does)."""
    found: dict = {}
    build = runner.build_cell

    def capture(deployment, overrides=None):
        cell = build(deployment, overrides)
        found.update(running(cell.context))
        return cell

    monkeypatch.setattr(runner, "build_cell", capture)
    return found


class CollideThenAck(RunControl):
    """After the first object is placed, the next MoveL collides (the controller drops the
    socket, SERVER.mod style); `ack_after` polls after the latch, the operator acknowledges
    through the control file (None: never)."""

    def __init__(self, run_dir: Path, emulators: dict, ack_after: int | None) -> None:
        super().__init__(run_dir)
        self.run_dir, self.emulators, self.ack_after = run_dir, emulators, ack_after
        self.latched_polls = None
        self.stop_after: int | None = None

    def observe(self, kind, data):
        if kind == "place" and not hasattr(self, "_armed"):
            self._armed = True
            self.emulators["arm"].inject("motion_fault", code=MOVE_L)
        if kind == "latched":
            self.latched_polls = 0

    def poll(self):
        if self.latched_polls is not None:
            self.latched_polls += 1
            if self.ack_after is not None and self.latched_polls == self.ack_after:
                send(self.run_dir, "ack")
            if self.stop_after is not None and self.latched_polls == self.stop_after:
                send(self.run_dir, "stop")
        return super().poll()


def suction_only(text: str) -> str:
    """The emulated cell without its jaws: the latch is under test here, and the cup's picks
    of the blob world are the same from run to run (the jaws' are not, between the
    emulators' threads)."""
    text = re.sub(r"\[tools\.gripper\].*?(?=\n\[)", "", text, flags=re.S)
    text = re.sub(r"\[devices\.gripper\].*?(?=\n\[)", "", text, flags=re.S)
    return text.replace('"suction", "gripper", "tote_scale"', '"suction", "tote_scale"')


def emulated_copy(tmp_path: Path, text: str | None = None) -> Path:
    source = tmp_path / "emulated-cup.toml"
    source.write_text(suction_only(text if text is not None else EMULATED.read_text()))
    return blob_deployment(source, tmp_path)


def run(tmp_path: Path, control_for, objects: int = 2) -> tuple[dict, object]:
    dep = load_deployment(emulated_copy(tmp_path))
    assert "gripper" not in dep.devices
    run_dir = tmp_path / "runs" / "r"
    summary = run_task(dep, RunOptions(seed=3, objects=objects, runs_dir=tmp_path / "runs", run_id="r",
                                       control=control_for(run_dir)), lambda line: None)
    return summary, load_trace(run_dir / "trace.jsonl")


def arm_motions(trace, after_tick: int, before_tick: int) -> list:
    return [e for e in trace.events if e["type"] == "hal" and e["device"] == "arm"
            and e["operation"] in ("move_to", "guarded_move", "home", "set_tool")
            and after_tick < e["tick"] < before_tick]


def test_a_collision_latches_until_an_operator_acknowledges_then_the_task_goes_on(tmp_path, emulators):
    summary, trace = run(tmp_path, lambda d: CollideThenAck(d, emulators, ack_after=15))
    assert summary["status"] == "finished: source is empty" and summary["objects_stowed"] == 2
    kinds = [e["type"] for e in trace.events if e["type"] in ("fault", "latched", "operator", "acknowledged",
                                                              "recovery")]
    assert kinds == ["fault", "latched", "operator", "acknowledged", "recovery"]
    fault = next(e for e in trace.events if e["type"] == "fault")
    assert fault["error"] == "ProtectiveStop" and "collision" in fault["detail"]
    latched = next(e for e in trace.events if e["type"] == "latched")
    acked = next(e for e in trace.events if e["type"] == "operator")
    assert acked["command"] == "ack" and acked["tick"] >= latched["tick"] + 10
    # while latched nothing was sent to the arm: not a reconnect, not a motion
    assert arm_motions(trace, latched["tick"], acked["tick"]) == []
    assert summary["faults"] == 1 and summary["recoveries"] == 1 and summary["state_matches_truth"]


def test_a_stop_while_latched_ends_the_run_without_moving(tmp_path, emulators):
    def control(d):
        c = CollideThenAck(d, emulators, ack_after=None)
        c.stop_after = 5
        return c

    summary, trace = run(tmp_path, control)
    assert summary["status"] == "stopped: operator stop (control file)"
    latched = next(e for e in trace.events if e["type"] == "latched")
    assert [e for e in trace.events if e["type"] == "held_after_latch"]
    assert not [e for e in trace.events if e["type"] in ("acknowledged", "recovery")]
    assert arm_motions(trace, latched["tick"], 10 ** 9) == []


def test_auto_resume_is_a_deployment_choice(tmp_path, emulators):
    text = EMULATED.read_text().replace('max_speed = 1.0        # m/s at the tool centre point',
                                        'max_speed = 1.0\nprotective_stop = "auto-resume"')
    dep = load_deployment(emulated_copy(tmp_path, text))
    assert dep.safety.protective_stop == "auto-resume"
    run_dir = tmp_path / "runs" / "r"
    summary = run_task(dep, RunOptions(seed=3, objects=2, runs_dir=tmp_path / "runs", run_id="r",
                                       control=CollideThenAck(run_dir, emulators, ack_after=None)), lambda line: None)
    trace = load_trace(run_dir / "trace.jsonl")
    assert summary["status"] == "finished: source is empty"
    assert not [e for e in trace.events if e["type"] == "latched"] and summary["recoveries"] == 1
