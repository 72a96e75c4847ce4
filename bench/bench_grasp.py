"""Benchmark: the parallel-jaw grasp baseline on the real ARC heightmap.

    python bench/bench_grasp.py [RUNS]          (default 30; at least 30)

Prints the machine, then the median [p10, p90] wall time of
`perception.grasp.grasp_affordance` (8 distinct jaw angles x 5 openings, dense over the
200 x 300 cells, plus flush grasps along the four walls) on the fused two-view
heightmap, and of `grasp_proposals` (20 proposals). There is no reference here: a
plain per-cell, per-angle loop over the rectangles is minutes, not milliseconds.
No target: exit status 0 whenever it runs.
Data: $PICKFIRST_ARC_DATA, else <repo>/../shared/data/arc2017.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

from perception.benchmark import compare, load_sample, machine_description, report  # noqa: E402
from perception.grasp import grasp_affordance, grasp_proposals  # noqa: E402
from perception.heightmap import fuse_heightmap  # noqa: E402


def main(argv: list[str]) -> int:
    runs = max(30, int(argv[0])) if argv else 30
    views, bgs, bounds = load_sample()
    hm = fuse_heightmap(views, bgs, bounds)
    print(machine_description())
    print(f"grasp baseline on a {hm.height.shape[0]} x {hm.height.shape[1]} heightmap, {runs} runs each, "
          "milliseconds: median [p10, p90]")
    print(report("grasp_affordance (grasp-down + flush)", compare(lambda: grasp_affordance(hm), None, runs)))
    print(report("grasp_affordance, flush=False", compare(lambda: grasp_affordance(hm, flush=False), None, runs)))
    gmap = grasp_affordance(hm)
    print(report("grasp_proposals, 20", compare(lambda: grasp_proposals(gmap), None, runs)))
    n_valid = int((gmap.confidence[:8] > 0).sum())
    print(f"valid grasp-down (cell, angle) pairs: {n_valid}; flush: {int((gmap.flush_confidence[:8] > 0).sum())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
