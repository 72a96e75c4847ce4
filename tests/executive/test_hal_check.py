"""`pickfirst hal check`: every device brought up and read once, a table, an exit status."""
from __future__ import annotations

import argparse
import io
import re
import subprocess
import sys
from pathlib import Path

from executive.commands.hal import check_deployment, cmd_check, format_table

ROOT = Path(__file__).resolve().parents[2]
EMULATED = ROOT / "deployments" / "emulated.toml"


def test_emulated_deployment_checks_every_device_ok():
    rows = check_deployment(EMULATED, {"objects": 2, "seed": 1})
    assert rows and all(r.ok for r in rows), format_table(rows)
    arm = next(r for r in rows if r.device == "arm")
    assert arm.backend == "abb" and arm.state == "active" and arm.latency_ms is not None
    assert "pose (0.600, 0.000, 0.550) m via 127.0.0.1:" in arm.detail
    assert {r.role for r in rows} >= {"arm", "suction", "camera", "scale", "catalog", "ground_truth"}
    assert {r.backend for r in rows} == {"abb", "epick", "robotiq", "mtsics", "canopen", "sim"}


def test_a_failing_device_is_listed_and_exits_1(tmp_path):
    text = EMULATED.read_text().replace('camera = "tote-1"', 'camera = "tote-9"')
    path = tmp_path / "cell.toml"
    path.write_text(text)
    out = io.StringIO()
    status = cmd_check(argparse.Namespace(deployment=path, seed=1, objects=2), out)
    assert status == 1
    table = out.getvalue()
    line = next(l for l in table.splitlines() if l.startswith("tote_cam_1"))
    assert "FAIL" in line and "no simulated camera 'tote-9'" in line
    assert next(l for l in table.splitlines() if l.startswith("arm ")).split()[4] == "OK"
    assert table.splitlines()[-1].endswith("devices OK; failed: tote_cam_1")


def test_an_unreachable_controller_fails_the_arm_quickly(tmp_path):
    text = re.sub(r"^\[emulation\].*?\n\n", "", EMULATED.read_text(), flags=re.S | re.M)  # no emulator: a lab's file
    assert "\n[emulation]" not in text
    text = text.replace("port = 5000", "port = 9\nconnect_timeout = 0.3")
    path = tmp_path / "cell.toml"
    path.write_text(text)
    rows = check_deployment(path, {"objects": 1})
    arm = next(r for r in rows if r.device == "arm")
    assert not arm.ok and arm.state == "fault"
    assert "DeviceDisconnected: arm: configure: cannot connect to the RAPID server at 127.0.0.1:9" in arm.detail
    assert all(r.ok for r in rows if r.backend == "sim")  # one failing device does not stop the others


def test_cli_table_and_bad_file(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "executive.cli", "hal", "check", "--deployment", str(EMULATED),
                           "--objects", "1"], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].split() == ["device", "role", "backend", "state", "status", "latency", "ms", "detail"]
    assert lines[-1].endswith("devices OK") and "FAIL" not in proc.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text(EMULATED.read_text().replace('ports = "ephemeral"', 'ports = "random"'))
    proc = subprocess.run([sys.executable, "-m", "executive.cli", "hal", "check", "--deployment", str(bad)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"pickfirst: {bad}: emulation.ports: expected 'ephemeral' or 'fixed', got 'random'"


def test_the_real_cell_example_configures_the_abb_driver():
    import tomllib

    from executive.config import _Reader
    from hal.backends.abb import AbbRapidArm
    from hal.safety import SafetyEnvelope

    raw = tomllib.loads((ROOT / "deployments" / "arc-cell.example.toml").read_text())
    assert "emulation" not in raw
    arm = dict(raw["devices"]["arm"])
    assert arm.pop("role") == "arm" and arm.pop("backend") == "abb"
    options = _Reader(Path("arc-cell.example.toml")).options(arm, AbbRapidArm.OPTIONS, "devices.arm")
    dev = AbbRapidArm("arm", SafetyEnvelope(max_speed=0.5), **options)
    assert dev.endpoint == "192.168.125.1:5000" and dev.logger_port == 5001
    # its tools come from [tools.*]: the cup first (active after configure), then the jaws
    from executive.config import load_deployment

    dev.declare_tools(load_deployment(ROOT / "deployments" / "arc-cell.example.toml").tools)
    assert dev.tools() == ("suction", "gripper") and dev.tool == "suction"
    assert dev._frame_of("suction")[0] == (0.0, 0.0, 0.32) and dev._frame_of("gripper")[0] == (0.0, 0.0, 0.24)
    assert dev.tool_spec("gripper").device == "gripper" and dev.kinematics is not None
