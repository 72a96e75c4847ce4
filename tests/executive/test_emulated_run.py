"""The stow task through the real ABB driver and its emulated controller, against the sim run."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from executive.config import DEFAULT_DEPLOYMENT, load_deployment
from executive.runner import RunOptions, run_task
from executive.trace import read_trace

from blob_world import blob_deployment

ROOT = Path(__file__).resolve().parents[2]
EMULATED = ROOT / "deployments" / "emulated.toml"


def attempts(run_dir: Path) -> list[tuple]:
    return [(e["primitive"], e["success"]) for e in read_trace(run_dir / "trace.jsonl") if e.get("type") == "attempt"]


def test_emulated_stow_matches_the_sim_run(tmp_path):
    sim = run_task(load_deployment(blob_deployment(DEFAULT_DEPLOYMENT, tmp_path)),
                   RunOptions(seed=3, objects=3, runs_dir=tmp_path, run_id="sim"), lambda line: None)
    emu_dep = load_deployment(blob_deployment(EMULATED, tmp_path))
    assert emu_dep.devices["arm"].backend == "abb"
    emu = run_task(emu_dep, RunOptions(seed=3, objects=3, runs_dir=tmp_path, run_id="emu"), lambda line: None)
    assert emu["status"] == sim["status"] == "finished: source is empty"
    assert emu["objects_stowed"] == sim["objects_stowed"] == 3
    assert emu["recognition_correct"] == sim["recognition_correct"]
    faults = [(e.get("device"), e.get("operation"), e.get("detail"))
              for e in read_trace(tmp_path / "emu" / "trace.jsonl") if e.get("type") == "fault"]
    assert emu["faults"] == 0, faults
    # the wire rounds targets to 0.1 mm and 1e-5 (open_abb's formats) and poses to 0.01 mm and 1e-3
    # (SERVER.mod's NumToStr): contact physics may then differ in an attempt, the outcome does not
    emu_attempts, sim_attempts = attempts(tmp_path / "emu"), attempts(tmp_path / "sim")
    assert sum(ok for _, ok in emu_attempts) == sum(ok for _, ok in sim_attempts) == 3
    assert abs(len(emu_attempts) - len(sim_attempts)) <= 2


def test_cli_emulated_run(tmp_path):
    # the blob world: the CLI's path through emulation is under test here, not how well ARC items are picked
    proc = subprocess.run([sys.executable, "-m", "executive.cli", "run", "--deployment",
                           str(blob_deployment(EMULATED, tmp_path)),
                           "--seed", "3", "--objects", "2", "--runs-dir", str(tmp_path), "--quiet"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["objects_total"] == 2 and summary["objects_stowed"] == 2
