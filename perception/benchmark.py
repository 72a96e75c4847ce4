"""Time perception on the real ARC two-view scene: `python -m perception.benchmark [RUNS]`.

Prints the median and 10th-90th percentile wall time (time.perf_counter) of
`fuse_heightmap` on both 640x480 views (with and without floor levelling) and of
`suction_affordance` + `suction_proposals` per view. Inputs are loaded once; each run
recomputes everything, background subtraction and floor fits included.
Data: $PICKFIRST_ARC_DATA, else <repo>/../shared/data/arc2017.
"""
from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable

import numpy as np

from perception.geometry import arc_bin_bounds, load_arc_bin_position, load_arc_view
from perception.heightmap import fuse_heightmap
from perception.preview import default_data_dir
from perception.suction import suction_affordance, suction_proposals


def _time(fn: Callable[[], object], runs: int) -> tuple[float, float, float]:
    fn()  # warm-up: first-call allocations and OpenCV's lazy init
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    ms = 1000.0 * np.asarray(ts)
    return float(np.median(ms)), float(np.percentile(ms, 10)), float(np.percentile(ms, 90))


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    runs = int(args[0]) if args else 30
    data = default_data_dir() / "two-view-bin"
    if not data.is_dir():
        print(f"ARC data not found at {data}", file=sys.stderr)
        return 1
    views = [load_arc_view(data, f"input-{i}") for i in (0, 1)]
    bgs = [load_arc_view(data, f"background-{i}") for i in (0, 1)]
    bounds = arc_bin_bounds(load_arc_bin_position(data))
    print(f"{os.cpu_count()} CPUs, {runs} runs each, milliseconds: median [p10, p90]")
    cases = {
        "fuse_heightmap, 2 views, levelled": lambda: fuse_heightmap(views, bgs, bounds),
        "fuse_heightmap, 2 views, raw poses": lambda: fuse_heightmap(views, bgs, bounds, level_floor=False),
    }
    for i in (0, 1):
        cases[f"suction_affordance, view {i}"] = lambda i=i: suction_affordance(views[i], bgs[i])
        smap = suction_affordance(views[i], bgs[i])
        cases[f"suction_proposals, view {i}"] = lambda s=smap: suction_proposals(s, bounds=bounds)
    for name, fn in cases.items():
        med, p10, p90 = _time(fn, runs)
        print(f"  {name:40s} {med:7.2f}  [{p10:.2f}, {p90:.2f}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
