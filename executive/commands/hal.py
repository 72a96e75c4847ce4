"""`pickfirst hal check`: bring up every device of a deployment, read it once, print a table.

    pickfirst hal check --deployment FILE [--seed N] [--objects N]

Each device is configured and activated on its own (one failing does not stop the
others), then read once: an arm's pose, a suction cup's, gripper's or scale's reading,
a camera's capture, the catalog's items, the ground truth's clock. The table has the
device, its role and backend, its state, the latency of that read and a detail (the
value read, or the error). Exit status 0 if every device is OK, 1 if any failed; a bad
deployment file is one line and exit status 2, as for `run`. Emulators of an
`[emulation]` section are started first, as `run` does.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from executive.config import DEFAULT_DEPLOYMENT, load_deployment
from hal.errors import HalError
from hal.interfaces import (
    Arm,
    Device,
    GroundTruth,
    LifecycleState,
    ParallelGripper,
    ProductCatalog,
    RGBDCamera,
    Scale,
    SuctionCup,
)

EXIT_FAILED = 1


@dataclass
class CheckRow:
    device: str
    role: str
    backend: str
    state: str
    ok: bool
    latency_ms: float | None
    detail: str


def _read(dev: Device) -> str:
    """One read of the device; returns a short description of the value."""
    if isinstance(dev, Arm):
        p = dev.pose()
        x, y, z = p.position
        return f"pose ({x:.3f}, {y:.3f}, {z:.3f}) m"
    if isinstance(dev, SuctionCup):
        r = dev.reading()
        return f"vacuum {r.vacuum_kpa:.1f} kPa, sealed {r.sealed}, on {r.on}"
    if isinstance(dev, ParallelGripper):
        r = dev.reading()
        return f"width {r.width * 1000:.1f} mm, object {r.object_detected}"
    if isinstance(dev, Scale):
        r = dev.reading()
        return f"{r.grams:.1f} g, stable {r.stable}"
    if isinstance(dev, RGBDCamera):
        f = dev.capture()
        valid = float((f.depth > 0).mean()) * 100.0
        return f"{f.color.shape[1]}x{f.color.shape[0]} frame, {valid:.0f}% depth, serial {f.serial}"
    if isinstance(dev, ProductCatalog):
        return f"{len(dev.items())} items"
    if isinstance(dev, GroundTruth):
        return f"sim time {dev.sim_time():.2f} s"
    return "no read for this role"


def _check_device(dev: Device, backend: str) -> CheckRow:
    try:
        if dev.state is LifecycleState.UNCONFIGURED:
            dev.configure()
        if dev.state is LifecycleState.INACTIVE:
            dev.activate()
        started = time.perf_counter()
        detail = _read(dev)
        latency = (time.perf_counter() - started) * 1000.0
        extra = getattr(dev, "endpoint", None)
        if extra:
            detail += f" via {extra}"
        logged = getattr(dev, "logged_pose", None)
        if callable(logged):  # a pose stream beside the command channel (ABB LOGGER.mod): wait for a record
            deadline = time.monotonic() + 1.0
            got = logged()
            while got is None and time.monotonic() < deadline:
                time.sleep(0.02)
                got = logged()
            detail += ", logger: no record yet" if got is None else f", logger record {got[1] * 1000:.0f} ms old"
        return CheckRow(dev.name, dev.role, backend, dev.state.value, True, latency, detail)
    except HalError as exc:
        return CheckRow(dev.name, dev.role, backend, dev.state.value, False, None, f"{type(exc).__name__}: {exc}")
    except Exception as exc:  # a backend bug must not hide the other devices' results
        return CheckRow(dev.name, dev.role, backend, dev.state.value, False, None,
                        f"{type(exc).__name__}: {exc}")


def check_deployment(path: Path, overrides: dict[str, Any] | None = None) -> list[CheckRow]:
    """Build the cell of a deployment (ConfigError if the file is bad), check every device, close."""
    from executive.cell_builder import build_cell

    deployment = load_deployment(path)
    cell = build_cell(deployment, overrides)
    rows = []
    try:
        for name, dev in cell.devices.items():
            rows.append(_check_device(dev, deployment.devices[name].backend))
    finally:
        cell.close()
    return rows


def format_table(rows: list[CheckRow]) -> str:
    head = ("device", "role", "backend", "state", "status", "latency ms", "detail")
    body = [(r.device, r.role, r.backend, r.state, "OK" if r.ok else "FAIL",
             "-" if r.latency_ms is None else f"{r.latency_ms:.1f}", r.detail) for r in rows]
    widths = [max(len(str(row[i])) for row in [head, *body]) for i in range(len(head) - 1)]
    lines = []
    for row in [head, *body]:
        cells = [str(c).ljust(w) if i != 5 else str(c).rjust(w) for i, (c, w) in enumerate(zip(row, widths))]
        lines.append("  ".join(cells) + "  " + str(row[-1]))
    return "\n".join(lines)


def register(subparsers: argparse._SubParsersAction) -> None:
    hal = subparsers.add_parser("hal", help="hardware checks on a deployment's devices")
    hal_sub = hal.add_subparsers(dest="hal_command", required=True)
    check = hal_sub.add_parser("check", help="configure, activate and read every device; print a table")
    check.add_argument("--deployment", type=Path, default=DEFAULT_DEPLOYMENT,
                       help="deployment TOML file (default: deployments/sim.toml)")
    check.add_argument("--seed", type=int, help="scene seed (sim backends)")
    check.add_argument("--objects", type=int, help="objects in the source (sim backends)")
    check.set_defaults(func=cmd_check)


def cmd_check(args: argparse.Namespace, out: TextIO | None = None) -> int:
    out = out or sys.stdout
    rows = check_deployment(args.deployment, {"seed": args.seed, "objects": args.objects})
    print(format_table(rows), file=out)
    failed = [r.device for r in rows if not r.ok]
    print(f"{len(rows) - len(failed)}/{len(rows)} devices OK" + (f"; failed: {', '.join(failed)}" if failed else ""),
          file=out)
    return EXIT_FAILED if failed else 0

