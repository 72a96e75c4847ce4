"""The stow task end to end in the pybullet cell: every layer, real physics, real perception."""
import json
import subprocess
import sys

import pytest

from executive.config import DEFAULT_DEPLOYMENT, load_deployment
from executive.runner import RunOptions, run_task
from executive.trace import FORMAT, read_trace

from blob_world import blob_deployment


def stow(tmp_path, seed, objects, run_id="run", deployment=None):
    """A stow in the blob world (the tree's logic, on an easy scene), or in `deployment`."""
    dep = load_deployment(deployment or blob_deployment(DEFAULT_DEPLOYMENT, tmp_path / "deployments"))
    lines = []
    summary = run_task(dep, RunOptions(seed=seed, objects=objects, runs_dir=tmp_path, run_id=run_id), lines.append)
    return summary, lines


def test_small_scene_is_stowed_completely_and_traced(tmp_path):
    summary, lines = stow(tmp_path, seed=3, objects=4)
    assert summary["status"] == "finished: source is empty"
    assert summary["objects_total"] == 4
    assert summary["objects_stowed"] == 4 and summary["remaining"] == []
    assert summary["recognition_correct"] == 4 == summary["recognitions"]
    assert summary["successes_total"] == 4 <= summary["attempts_total"]
    assert summary["state_matches_truth"] is True and summary["state"]["tote"] == []
    assert set(summary["attempts"]) <= {"suction-down", "suction-side", "grasp-down", "flush-grasp"}
    assert summary["sim_s"] > 0 and summary["wall_s"] > 0
    assert any("placed" in line for line in lines)  # progress was shown

    run_dir = tmp_path / "run"
    on_disk = json.loads((run_dir / "summary.json").read_text())
    assert on_disk["objects_stowed"] == 4
    records = read_trace(run_dir / "trace.jsonl")
    header, rest = records[0], records[1:]
    assert header["kind"] == "header" and header["format"] == FORMAT
    names = [n["name"] for n in header["tree"]]
    assert names[0] == "stow" and "pick with primitive" in names and "recognize" in names
    ticks = [r for r in rest if r["kind"] == "tick"]
    assert ticks[-1]["status"] == "SUCCESS" and all(t["status"] != "SUCCESS" for t in ticks[:-1])
    ids = {n["id"] for n in header["tree"]}
    assert all(i in ids for t in ticks for i in t.get("visited", []) + [c[0] for c in t.get("changes", [])])
    events = [r for r in rest if r["kind"] == "event"]
    attempts = [e for e in events if e["type"] == "attempt"]
    assert len(attempts) == summary["attempts_total"]
    recognitions = [e for e in events if e["type"] == "recognition"]
    assert all(e["name"] == e["truth"] for e in recognitions)
    assert len([e for e in events if e["type"] == "place" and e["confirmed"]]) == 4


def test_same_seed_same_run(tmp_path):
    a, _ = stow(tmp_path, seed=4, objects=3, run_id="a")
    b, _ = stow(tmp_path, seed=4, objects=3, run_id="b")

    def attempts(run):
        return [(e["primitive"], e["position"], e["success"]) for e in read_trace(tmp_path / run / "trace.jsonl")
                if e.get("type") == "attempt"]

    assert attempts("a") == attempts("b")
    assert a["sim_s"] == b["sim_s"]


def test_the_default_demo_stows_ten_arc_items(tmp_path):
    """`make demo`: 10 ARC items (5 known, 5 novel) through the sensor models, against a
    catalog of 40; the bounds sit a little under what it measures (README)."""
    summary, _ = stow(tmp_path, seed=None, objects=None, deployment=DEFAULT_DEPLOYMENT)
    assert summary["objects_total"] == 10
    assert summary["objects_stowed"] >= DEMO_MIN_STOWED
    assert summary["recognition_correct"] >= DEMO_MIN_RECOGNIZED
    accounted = summary["objects_stowed"] + len(summary["remaining"]) + len(summary.get("lost", []))
    assert summary["state_matches_truth"] is not None and accounted >= DEMO_MIN_STOWED


def test_cli_run_prints_a_json_summary_and_writes_the_run(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "executive.cli", "run", "--seed", "3", "--objects", "2",
                           "--runs-dir", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["objects_total"] == 2
    assert (tmp_path / summary["run_dir"].split("/")[-1] / "trace.jsonl").exists()
    assert "pickfirst: stow run" in proc.stderr and "pybullet build time" not in proc.stderr


def test_the_learned_two_stage_recognizer_runs_in_the_tree(tmp_path):
    """[perception] recognizer = "two-stage" with the shipped model: ARC items recognized
    by the networks (all four cameras fused) and the weight; the trace says which."""
    text = DEFAULT_DEPLOYMENT.read_text() + '\n[perception]\nrecognizer = "two-stage"\n'
    path = tmp_path / "learned.toml"
    path.write_text(text)
    summary, _ = stow(tmp_path, seed=3, objects=3, run_id="learned", deployment=path)
    header = read_trace(tmp_path / "learned" / "trace.jsonl")[0]
    assert header["recognizer"]["kind"] == "two-stage" and header["recognizer"]["model"].endswith(".pt")
    assert header["recognizer"]["colour_fusion"] is True  # the shipped model carries colour temperatures
    events = [r for r in read_trace(tmp_path / "learned" / "trace.jsonl") if r.get("type") == "recognition"]
    assert summary["recognitions"] == len(events) >= 2
    assert all(e["views_seen"] >= 2 for e in events)  # several cameras, fused
    assert summary["recognition_correct"] >= len(events) - 1


def test_the_affordance_networks_run_in_the_tree(tmp_path):
    """[perception] suction = "fcn", grasp = "fcn" with model files: the tree's proposals
    come from the networks (an untrained tiny pair here: bookkeeping, not skill), every
    view in one pass; the trace says which models; every object is accounted for."""
    import torch

    from perception.affordance_training import MODEL_FORMAT
    from perception.nets.affordance import GraspFCN, SuctionFCN

    torch.manual_seed(0)
    for kind, net in (("suction", SuctionFCN(18, 4, 0.5)), ("grasp", GraspFCN(18, 4, 16, 0.5))):
        torch.save({"format": MODEL_FORMAT, "kind": kind, "config": {"depth": 18, "width": 4, "scale": 0.5},
                    "state_dict": net.state_dict(), "trained": {"steps": 0}}, tmp_path / f"{kind}.pt")
    extra = ('\n[perception]\nsuction = "fcn"\nsuction_model = "../suction.pt"\n'
             'grasp = "fcn"\ngrasp_model = "../grasp.pt"\n')
    path = blob_deployment(DEFAULT_DEPLOYMENT, tmp_path / "deployments", extra=extra)
    summary, _ = stow(tmp_path, seed=3, objects=2, run_id="fcn", deployment=path)
    records = read_trace(tmp_path / "fcn" / "trace.jsonl")
    assert records[0]["affordances"] == {"suction": {"kind": "fcn", "model": str(tmp_path / "suction.pt")},
                                         "grasp": {"kind": "fcn", "model": str(tmp_path / "grasp.pt")}}
    assert summary["attempts_total"] >= 1
    assert summary["state_matches_truth"] is True
    assert summary["objects_stowed"] + len(summary["remaining"]) == 2


def test_budget_spent_finishes_cleanly_and_lists_what_remains(tmp_path):
    dep = load_deployment(blob_deployment(DEFAULT_DEPLOYMENT, tmp_path))
    summary = run_task(dep, RunOptions(seed=3, objects=4, budget_s=5.0, runs_dir=tmp_path, run_id="r"),
                       lambda line: None)
    assert summary["status"].startswith("finished: budget spent")
    assert summary["objects_stowed"] + len(summary["remaining"]) == 4
    assert len(summary["remaining"]) >= 2


def test_a_device_that_fails_to_start_is_one_line_and_exit_3(tmp_path):
    text = DEFAULT_DEPLOYMENT.read_text().replace('camera = "tote-1"', 'camera = "tote-9"')
    path = tmp_path / "cell.toml"
    path.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "executive.cli", "run", "--deployment", str(path),
                           "--runs-dir", str(tmp_path / "runs")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 3
    lines = [l for l in proc.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("pickfirst: device error: tote_cam_1: configure: "
                                                   "no simulated camera 'tote-9'")
    summaries = list((tmp_path / "runs").glob("*/summary.json"))
    assert len(summaries) == 1 and json.loads(summaries[0].read_text())["status"] == "error"


FAULTS = """
[[faults]]
device = "tote_cam_0"
operation = "capture"
error = "disconnected"
every = 3

[[faults]]
device = "arm"
operation = "guarded_move"
error = "fault"
at = [2]
"""


def test_injected_camera_and_arm_faults_are_recovered_and_nothing_is_lost(tmp_path):
    path = blob_deployment(DEFAULT_DEPLOYMENT, tmp_path, "faulty.toml", extra=FAULTS)
    summary = run_task(load_deployment(path), RunOptions(seed=3, objects=4, runs_dir=tmp_path, run_id="f"),
                       lambda line: None)
    assert summary["status"] == "finished: source is empty"
    assert summary["objects_stowed"] == 4
    assert summary["faults_injected"] >= 3 and summary["faults"] == summary["faults_injected"]
    assert summary["recoveries"] == summary["faults_injected"] and summary["recoveries_failed"] == 0
    assert summary["state_matches_truth"] is True and summary["state_discrepancies"] == 0
    events = [r for r in read_trace(tmp_path / "f" / "trace.jsonl") if r.get("kind") == "event"]
    recovered = {e["device"] for e in events if e["type"] == "recovery" and e["ok"]}
    assert recovered == {"tote_cam_0", "arm"}


FAULT_DEPLOYMENT = DEFAULT_DEPLOYMENT.parent / "sim-faults.toml"
#: What the default demo (seed 7) must at least do; it measured 9 stowed and 9 recognized (README).
DEMO_MIN_STOWED = 6
DEMO_MIN_RECOGNIZED = 6


@pytest.mark.slow
@pytest.mark.parametrize("seed", [7, 13])  # 13 once stopped early on a 1 cm stick it did not see
def test_acceptance_twenty_objects_known_and_novel(tmp_path, seed):
    """Issue #4: 20 objects (10 known, 10 novel) all stowed, >= 80% pick success, every identity right."""
    summary, _ = stow(tmp_path, seed=seed, objects=20)
    assert summary["objects_stowed"] == 20 and summary["remaining"] == []
    assert summary["recognition_correct"] == 20 == summary["recognitions"]
    assert summary["success_rate"] >= 0.8, summary["attempts"]
    assert summary["state_matches_truth"] is True


@pytest.mark.slow
def test_acceptance_twenty_objects_with_camera_disconnects_and_an_arm_fault(tmp_path):
    """Issue #4: a camera disconnect about every 10 picks and one arm fault; nothing is lost."""
    summary = run_task(load_deployment(blob_deployment(FAULT_DEPLOYMENT, tmp_path)),
                       RunOptions(runs_dir=tmp_path, run_id="faults"),
                       lambda line: None)
    assert summary["objects_stowed"] == 20 and summary["remaining"] == []
    assert summary["faults_injected"] >= 3 and summary["faults"] == summary["faults_injected"]
    assert summary["recoveries"] == summary["faults_injected"] and summary["recoveries_failed"] == 0
    assert summary["state_matches_truth"] is True
