"""Benchmark: the suction baseline on each 640 x 480 view of the real ARC capture,
against the plain reference in the same run.

    python bench/bench_suction.py [RUNS]        (default 40; at least 30)

Prints the machine, then the median [p10, p90] wall time of
`perception.suction.suction_affordance` (background subtraction, normals, normal
variance, blur) per view and of `perception.reference.suction_affordance_reference`
((H, W, 3) float64 clouds, np.cross normals, integral-image statistics) with the ratio
of the medians; then `suction_proposals` and the heightmap variant
`heightmap_suction` (no reference). Target: <= 50 ms per view.
Exit status 1 when the target is missed (bench/run_all.py reports it).
Data: $PICKFIRST_ARC_DATA, else <repo>/../shared/data/arc2017.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

from perception.benchmark import compare, load_sample, machine_description, report  # noqa: E402
from perception.heightmap import fuse_heightmap  # noqa: E402
from perception.reference import suction_affordance_reference  # noqa: E402
from perception.suction import heightmap_suction, suction_affordance, suction_proposals  # noqa: E402

TARGET_MS = 50.0


def main(argv: list[str]) -> int:
    runs = max(30, int(argv[0])) if argv else 40
    views, bgs, bounds = load_sample()
    print(machine_description())
    print(f"suction baseline, {runs} runs each (alternating blocks), milliseconds: median [p10, p90]")
    worst = 0.0
    for i in range(len(views)):
        result = compare(lambda i=i: suction_affordance(views[i], bgs[i]),
                         lambda i=i: suction_affordance_reference(views[i], bgs[i]), runs)
        print(report(f"suction_affordance, view {i} (640 x 480)", result))
        worst = max(worst, result["fast"][0])
    for i in range(len(views)):
        smap = suction_affordance(views[i], bgs[i])
        print(report(f"suction_proposals, view {i}", compare(lambda s=smap: suction_proposals(s, bounds=bounds),
                                                             None, runs)))
    hm = fuse_heightmap(views, bgs, bounds)
    print(report("heightmap_suction, 200 x 300 cells", compare(lambda: heightmap_suction(hm), None, runs)))
    verdict = "meets" if worst <= TARGET_MS else "MISSES"
    print(f"slowest view: median {worst:.2f} ms, {verdict} the {TARGET_MS:.0f} ms target")
    return 0 if worst <= TARGET_MS else 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
