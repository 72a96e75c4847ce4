"""Benchmark: two-view 640 x 480 heightmap fusion on the real ARC capture, against the
plain reference in the same run.

    python bench/bench_heightmap.py [RUNS]      (default 40; at least 30)

Prints the machine, then per case the median [p10, p90] wall time of
`perception.heightmap.fuse_heightmap` and of `perception.reference.fuse_heightmap_reference`
(one view at a time, float64 world points, no caches or tables) and the ratio of the
medians. Target: the default (levelled, with backgrounds) case <= 10 ms median. The
default runs on one thread; "threads=2" splats the two views on two threads.
Exit status 1 when the target is missed (bench/run_all.py reports it).
Data: $PICKFIRST_ARC_DATA, else <repo>/../shared/data/arc2017.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

from perception.benchmark import compare, load_sample, machine_description, report  # noqa: E402
from perception.heightmap import fuse_heightmap  # noqa: E402
from perception.reference import fuse_heightmap_reference  # noqa: E402

TARGET_MS = 10.0


def main(argv: list[str]) -> int:
    runs = max(30, int(argv[0])) if argv else 40
    views, bgs, bounds = load_sample()
    print(machine_description())
    print(f"two-view fusion, 2 x {views[0].depth.shape[1]} x {views[0].depth.shape[0]} -> 200 x 300 cells, "
          f"{runs} runs each (alternating blocks), milliseconds: median [p10, p90]")
    cases = {
        "levelled, with backgrounds (default)": ({}, {}),
        "  the same on two threads (threads=2)": ({"threads": 2}, {}),
        "raw poses, with backgrounds": ({"level_floor": False}, {"level_floor": False}),
        "no backgrounds (trees/perceive.py)": None,
    }
    worst = 0.0
    for name, options in cases.items():
        if options is None:
            fast = lambda: fuse_heightmap(views, None, bounds)  # noqa: E731
            ref = lambda: fuse_heightmap_reference(views, None, bounds)  # noqa: E731
        else:
            fast = lambda o=options[0]: fuse_heightmap(views, bgs, bounds, **o)  # noqa: E731
            ref = lambda o=options[1]: fuse_heightmap_reference(views, bgs, bounds, **o)  # noqa: E731
        result = compare(fast, ref, runs)
        print(report(name, result))
        if options == ({}, {}):
            worst = result["fast"][0]
    verdict = "meets" if worst <= TARGET_MS else "MISSES"
    print(f"default case: median {worst:.2f} ms, {verdict} the {TARGET_MS:.0f} ms target")
    return 0 if worst <= TARGET_MS else 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
