"""Time perception on the real ARC two-view scene: `python -m perception.benchmark [RUNS]`.

Helpers shared by the benchmark scripts in bench/ (`bench_heightmap.py`,
`bench_suction.py`, `bench_grasp.py`): the machine description, the sample data, and
`compare`, which times an optimised function and its plain reference
(`perception.reference`) in the same run, in alternating blocks so that a change in
the machine's load hits both alike. Inputs are loaded once; every run recomputes
everything (background subtraction, floor levelling from the cache, ...).
Data: $PICKFIRST_ARC_DATA, else <repo>/../shared/data/arc2017.
"""
from __future__ import annotations

import os
import platform
import sys
import time
from collections.abc import Callable

import cv2
import numpy as np

from perception.geometry import load_arc_scene
from perception.preview import default_data_dir

#: Runs per block; fast and reference blocks alternate.
BLOCK = 10


def machine_description() -> str:
    """CPU model, cores, Python, numpy and OpenCV versions (and OpenCV's thread count)."""
    model = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return (f"{model}, {os.cpu_count()} cores; Python {platform.python_version()}, numpy {np.__version__}, "
            f"OpenCV {cv2.__version__} ({cv2.getNumThreads()} threads)")


def load_sample():
    """(views, backgrounds, bounds) of the ARC two-view scene, or exit with a message."""
    folder = default_data_dir() / "two-view-bin"
    if not folder.is_dir():
        print(f"ARC data not found at {folder} (set PICKFIRST_ARC_DATA)", file=sys.stderr)
        raise SystemExit(1)
    return load_arc_scene(folder)


def _stats(ts: list[float]) -> tuple[float, float, float]:
    ms = 1000.0 * np.asarray(ts)
    return float(np.median(ms)), float(np.percentile(ms, 10)), float(np.percentile(ms, 90))


def time_one(fn: Callable[[], object], runs: int) -> tuple[float, float, float]:
    """(median, p10, p90) milliseconds of `runs` calls after one warm-up call."""
    fn()
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return _stats(ts)


def compare(fast: Callable[[], object], reference: Callable[[], object] | None, runs: int) -> dict:
    """Time `fast` and `reference` `runs` times each, in alternating blocks of BLOCK runs."""
    fast()  # warm-up: first-call allocations, caches, OpenCV's lazy init
    if reference is not None:
        reference()
    tf: list[float] = []
    tr: list[float] = []
    while len(tf) < runs:
        for fn, ts in ((fast, tf), (reference, tr)):
            if fn is None:
                continue
            for _ in range(min(BLOCK, runs - len(ts))):
                t0 = time.perf_counter()
                fn()
                ts.append(time.perf_counter() - t0)
    out = {"fast": _stats(tf)}
    if reference is not None:
        out["reference"] = _stats(tr)
        out["speedup"] = out["reference"][0] / out["fast"][0]
    return out


def report(name: str, result: dict) -> str:
    """One line: median [p10, p90] of the fast path, of the reference, and their ratio."""
    med, p10, p90 = result["fast"]
    line = f"  {name:44s} {med:8.2f} ms [{p10:.2f}, {p90:.2f}]"
    if "reference" in result:
        rmed, rp10, rp90 = result["reference"]
        line += f"   reference {rmed:8.2f} ms [{rp10:.2f}, {rp90:.2f}]   x{result['speedup']:.1f}"
    return line


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    runs = int(args[0]) if args else 30
    from perception.grasp import grasp_affordance, grasp_proposals
    from perception.heightmap import fuse_heightmap
    from perception.suction import suction_affordance, suction_proposals

    views, bgs, bounds = load_sample()
    print(machine_description())
    print(f"{runs} runs each, milliseconds: median [p10, p90]")
    hm = fuse_heightmap(views, bgs, bounds)
    gmap = grasp_affordance(hm)
    cases = {
        "fuse_heightmap, 2 views, levelled": lambda: fuse_heightmap(views, bgs, bounds),
        "fuse_heightmap, 2 views, raw poses": lambda: fuse_heightmap(views, bgs, bounds, level_floor=False),
        "fuse_heightmap, 2 views, no backgrounds": lambda: fuse_heightmap(views, None, bounds),
        "grasp_affordance, 200 x 300": lambda: grasp_affordance(hm),
        "grasp_proposals, 20": lambda: grasp_proposals(gmap),
    }
    for i in (0, 1):
        cases[f"suction_affordance, view {i}"] = lambda i=i: suction_affordance(views[i], bgs[i])
        smap = suction_affordance(views[i], bgs[i])
        cases[f"suction_proposals, view {i}"] = lambda s=smap: suction_proposals(s, bounds=bounds)
    for name, fn in cases.items():
        print(report(name, {"fast": time_one(fn, runs)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
