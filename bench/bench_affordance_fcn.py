"""Benchmark: the affordance FCNs (perception/nets/affordance.py) against the geometric
baselines, in the same run, on the real ARC capture.

    python bench/bench_affordance_fcn.py [--runs N] [--device cpu|cuda] [--depth 18] [--widths 16,64] [--strides 32,8]

Prints the machine, then median [p10, p90] milliseconds of:
- the suction FCN on one 640 x 480 view, and on every view of the capture in one batch,
  at full and half resolution (`scale`), against `perception.suction.suction_affordance`
  on one view;
- the grasp FCN over 16 rotations of the fused heightmap (one batch), against
  `perception.grasp.grasp_affordance` (the baseline's 8 angles x 5 openings and flush grasps).
The ratio is the baseline's median over the FCN's (below 1: the FCN is slower). The paper
reports 0.06 s per suction image and 16 x 0.05 s for the grasp rotations on a GPU; the
lines say how this run compares. The networks are untrained here: speed does not depend
on the weights. `width` 64 is torchvision's ResNet width (the paper's towers); 16 is what
pickfirst trains on a 2-core CPU; output stride 8 (dilated trunks) is what the trained
models use, 32 the paper's. Exit status 0 (no target on a CPU; the GPU figures are
reported against the paper's).
Data: $PICKFIRST_ARC_DATA, else <repo>/../shared/data/arc2017.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

import numpy as np  # noqa: E402
import torch  # noqa: E402

from perception.benchmark import compare, load_sample, machine_description, report  # noqa: E402
from perception.grasp import grasp_affordance  # noqa: E402
from perception.heightmap import fuse_heightmap  # noqa: E402
from perception.nets.affordance import GraspFCN, SuctionFCN  # noqa: E402
from perception.suction import suction_affordance  # noqa: E402

PAPER_SUCTION_MS = 60.0
PAPER_GRASP_MS = 16 * 50.0


def _tensors(views, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    color = torch.from_numpy(np.stack([v.color for v in views])).permute(0, 3, 1, 2).float().div(255.0)
    depth = torch.from_numpy(np.stack([v.depth for v in views])).unsqueeze(1).float()
    return color.to(device), depth.to(device)


def _heightmap_tensors(hm, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    color = torch.from_numpy(np.ascontiguousarray(hm.color)).permute(2, 0, 1).unsqueeze(0).float().div(255.0)
    height = torch.from_numpy(np.ascontiguousarray(hm.height)).unsqueeze(0).unsqueeze(0).float()
    return color.to(device), height.to(device)


def _timed(fn, device: torch.device):
    def run():
        with torch.no_grad():
            fn()
        if device.type == "cuda":
            torch.cuda.synchronize()
    return run


def _versus(name: str, timed: dict) -> str:
    """One line for an FCN timed against its baseline (`compare` ran the baseline first)."""
    line = report(name, {"fast": timed["reference"], "reference": timed["fast"],
                         "speedup": timed["fast"][0] / timed["reference"][0]})
    return line.replace("reference", "baseline ")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="timed runs of each (after a warm-up)")
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    ap.add_argument("--depth", type=int, default=18, help="ResNet depth of the towers (18, 34, 50, 101)")
    ap.add_argument("--widths", default="16,64", help="comma-separated ResNet widths (64: torchvision's)")
    ap.add_argument("--strides", default="32,8", help="comma-separated output strides of the towers (32, 16, 8)")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be >= 1")
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        ap.error("--device cuda: no CUDA device here")
    torch.manual_seed(0)
    views, bgs, bounds = load_sample()
    hm = fuse_heightmap(views, bgs, bounds)
    color, depth = _tensors(views, device)
    hm_color, hm_height = _heightmap_tensors(hm, device)
    print(machine_description())
    print(f"device {device}; {args.runs} runs each; milliseconds: median [p10, p90]; "
          f"ratio = baseline / FCN (same run)")
    baseline_suction = lambda: suction_affordance(views[0], bgs[0])  # noqa: E731
    baseline_grasp = lambda: grasp_affordance(hm)  # noqa: E731
    for width in (int(w) for w in args.widths.split(",")):
        for stride in (int(s) for s in args.strides.split(",")):
            for scale in (1.0, 0.5):
                net = SuctionFCN(args.depth, width, scale, output_stride=stride).to(device).eval()
                one = compare(baseline_suction, _timed(lambda: net.affordance(color[:1], depth[:1]), device), args.runs)
                fcn_ms = one["reference"][0]
                tag = f"r{args.depth} w{width} os{stride} x{scale:g}"
                print(_versus(f"suction FCN {tag}, 1 view", one))
                batch = compare(_timed(lambda: net.affordance(color, depth), device), None, args.runs)
                print(report(f"suction FCN {tag}, {len(views)} views batched", batch))
                print(f"    {fcn_ms / PAPER_SUCTION_MS:.1f} times the paper's {PAPER_SUCTION_MS:.0f} ms per image (its GPU)")
            for scale in (1.0, 0.5):
                net = GraspFCN(args.depth, width, rotations=16, scale=scale, output_stride=stride).to(device).eval()
                g = compare(baseline_grasp, _timed(lambda: net(hm_color, hm_height), device), max(1, args.runs // 2))
                fcn_ms = g["reference"][0]
                print(_versus(f"grasp FCN r{args.depth} w{width} os{stride} x{scale:g}, 16 rotations "
                              f"{hm.height.shape[0]}x{hm.height.shape[1]}", g))
                print(f"    {fcn_ms / PAPER_GRASP_MS:.1f} times the paper's 16 x 50 ms (its GPU)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
