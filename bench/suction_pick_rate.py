"""Benchmark: top-1 suction pick success in the physics sim, with and without re-scoring.

    python bench/suction_pick_rate.py [--seeds 100-104] [--objects 20] [--picks 10]
                                      [--mode both|baseline|rescored] [--jobs 1] [--verbose]
                                      [--setting NAME=VALUE ...]

For every seed: build the tote scene (`sim.layout.default_layout()`, `--objects` objects
of `sim.objects.default_object_set(seed, n, porous_fraction=0.0)`), then `--picks` times:
render the tote's two overhead cameras, propose suction spots as `trees/perceive.py`
does (object mask inside the tote's walls, eroded by `lip_margin_px`,
`suction_affordance`, `suction_proposals(peaks_only=False)`, both views, best first),
in "rescored" mode re-score each view's proposals with
`perception.suction_quality.seal_quality(view, proposals, object_mask, context_views=[the
other view])`, and physically try the top-1 with the sim effector as `trees/pick.py`
does: over the pre-pose at travel height, down to the pre-pose 8 cm back along the
normal, guarded move along -normal up to 3 cm past the surface (never into the floor) at
0.15 m/s, vacuum on, lift 10 cm; success = still held. A picked object is removed from
the world; a failed spot is suppressed (no proposal within 2 cm of it is tried again in
that scene, as the planner does) and the scene goes on as it now is. A scene stops
early when no proposal is left ("no-proposal": not an attempt).

Prints per seed and in total: successes / attempts and the failure reasons
(`SealResult.reason`: "edge", "rough", "angle", "torque"; "no-contact" = the guarded
move touched nothing; "no-contact(other)" = the tool stopped on something, but no
graspable body was under the cup's centre), and seal_quality's time per view. Sim ground
truth is used for this bookkeeping only, never by the perception being measured.
Exit status 1 when the rescored rate misses TARGET. `--jobs 2` runs scenes in parallel.

Defaults of `seal_quality` were tuned on seeds 100-104; seeds 200-204 are held out.
"""
from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from perception.suction import suction_affordance, suction_proposals  # noqa: E402
from perception.types import CameraView, SuctionProposal  # noqa: E402
from sim.layout import default_layout  # noqa: E402
from sim.objects import default_object_set  # noqa: E402
from sim.pb import p  # noqa: E402
from sim.render import cam_to_world, intrinsics_matrix  # noqa: E402
from sim.world import SimWorld  # noqa: E402
from trees.motion import above, pose_along  # noqa: E402
from trees.perceive import WALL_MARGIN, location_bounds, object_mask  # noqa: E402
from trees.pick import overshoot_above_floor  # noqa: E402

# The tree's defaults (trees/context.py, executive/config.py).
SAFE_Z = 0.35
APPROACH_DISTANCE = 0.08
APPROACH_OVERSHOOT = 0.03
APPROACH_SPEED = 0.15
TRAVEL_SPEED = 1.0
LIFT = 0.10
LIP_MARGIN_PX = 6
MAX_PROPOSALS = 100
SPACING_PX = 12
SUPPRESSION_RADIUS = 0.02
TARGET = 0.85  # top-1 success with re-scoring, non-porous objects


@dataclass
class Attempt:
    seed: int
    index: int
    success: bool
    reason: str
    score: float
    target: str | None  # object under the spot (ground truth, bookkeeping only)
    first_hit: str | None  # what the guarded move touched first


def parse_seeds(text: str) -> list[int]:
    """'100-104' or '100,102,107' -> list of seeds."""
    seeds: list[int] = []
    for part in text.split(","):
        if "-" in part:
            lo, hi = part.split("-")
            seeds.extend(range(int(lo), int(hi) + 1))
        elif part:
            seeds.append(int(part))
    return seeds


def build_world(seed: int, objects: int) -> SimWorld:
    """The default cell with `objects` non-porous objects of `seed` settled in the tote."""
    return SimWorld(default_layout(), default_object_set(seed, objects, porous_fraction=0.0), seed=seed)


def capture(world: SimWorld) -> list[CameraView]:
    """The tote's two overhead cameras, as the HAL's sim cameras hand them to the tree."""
    views = []
    for name in ("tote-0", "tote-1"):
        color, depth = world.render(name)
        spec = world.cameras[name]
        views.append(CameraView(color, depth, intrinsics_matrix(spec), cam_to_world(spec)))
    return views


def propose(views: list[CameraView], rescore, timings: list[float]) -> list[SuctionProposal]:
    """The proposals of trees/perceive.py's ProposeSuction, re-scored per view if `rescore`."""
    tote = default_layout().bin("tote")
    inner = location_bounds(tote.center, tote.size, tote.wall_height, margin=WALL_MARGIN)
    out: list[SuctionProposal] = []
    for i, view in enumerate(views):
        objects = object_mask(view, inner)
        k = 2 * LIP_MARGIN_PX + 1
        mask = cv2.erode(objects.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
        smap = suction_affordance(view, foreground=mask)
        props = suction_proposals(smap, max_proposals=MAX_PROPOSALS, min_distance_px=SPACING_PX, bounds=inner,
                                  peaks_only=False, view_index=i)
        if rescore is not None:  # the un-eroded mask; the other camera as context
            t0 = time.perf_counter()
            props = rescore(view, props, objects, context_views=[v for j, v in enumerate(views) if j != i])
            timings.append(time.perf_counter() - t0)
        out.extend(props)
    out.sort(key=lambda q: -q.score)
    return out


def body_under(world: SimWorld, proposal: SuctionProposal) -> int | None:
    """Ground truth for the report: the body whose surface the spot lies on."""
    n = np.asarray(proposal.normal, float)
    start = np.asarray(proposal.position, float) + 0.01 * n
    hit = p.rayTest(start.tolist(), (start - 0.03 * n).tolist(), physicsClientId=world.client)[0]
    return hit[0] if hit[0] >= 0 else None


def describe(world: SimWorld, body: int | None) -> str | None:
    """An object's name, 'static' for the floor and bin walls, None for nothing."""
    if body is None:
        return None
    return world.name_of(body) or "static"


def try_pick(world: SimWorld, proposal: SuctionProposal) -> tuple[bool, str, int | None]:
    """Execute one suction attempt as trees/pick.py does; (held, reason, first body touched)."""
    eff = world.effector
    obstacles = world.obstacles()
    axis = -np.asarray(proposal.normal, float)
    axis /= np.linalg.norm(axis)
    target = np.asarray(proposal.position, float)
    floor_z = default_layout().bin("tote").center[2]
    pre = pose_along(target, axis, APPROACH_DISTANCE)
    goal = pose_along(target, axis, -overshoot_above_floor(target, axis, APPROACH_OVERSHOOT, floor_z))
    over = above(pre.xyz, SAFE_Z, axis)
    eff.move(over.xyz, np.asarray(over.orientation), TRAVEL_SPEED, False, obstacles)
    eff.move(pre.xyz, np.asarray(pre.orientation), TRAVEL_SPEED, False, obstacles)
    out = eff.move(goal.xyz, np.asarray(goal.orientation), APPROACH_SPEED, True, obstacles)
    if not out.hit:
        return False, "no-contact", None
    seal = eff.activate_suction(world.masses(), world.porous())
    if seal.sealed:
        lift = eff.position + np.array([0.0, 0.0, LIFT])
        eff.move(lift, eff.orientation, APPROACH_SPEED, False, obstacles)
        return eff.held is not None, seal.reason if eff.held is not None else "dropped", out.hit_body
    eff.release()
    reason = seal.reason
    if reason == "no-contact":
        reason = "no-contact(other)"
    return False, reason, out.hit_body


def go_home(world: SimWorld) -> None:
    """Back out of the cameras' view (straight up to travel height, then home)."""
    eff = world.effector
    obstacles = world.obstacles()
    up = eff.position.copy()
    up[2] = max(up[2], SAFE_Z)
    eff.move(up, eff.orientation, TRAVEL_SPEED, False, obstacles)
    eff.move(np.asarray(world.layout.home, float), np.array([1.0, 0.0, 0.0, 0.0]), TRAVEL_SPEED, False, obstacles)


def remove_held(world: SimWorld) -> None:
    """Let go of the held object and take it out of the world (it was stowed)."""
    body = world.effector.release()
    if body is None:
        return
    name = world.name_of(body)
    p.removeBody(body, physicsClientId=world.client)
    if name is not None:
        del world.objects[name]


def run_scene(seed: int, objects: int, picks: int, rescore, timings: list[float], verbose: bool) -> list[Attempt]:
    world = build_world(seed, objects)
    attempts: list[Attempt] = []
    failed: list[np.ndarray] = []
    try:
        for k in range(picks):
            props = propose(capture(world), rescore, timings)
            props = [q for q in props
                     if all(np.linalg.norm(q.position - f) >= SUPPRESSION_RADIUS for f in failed)]
            if not props:
                attempts.append(Attempt(seed, k, False, "no-proposal", 0.0, None, None))
                break
            best = props[0]
            tgt = body_under(world, best)
            ok, reason, hit = try_pick(world, best)
            a = Attempt(seed, k, ok, reason, best.score, describe(world, tgt), describe(world, hit))
            attempts.append(a)
            if verbose:
                print(f"  seed {seed} pick {k}: {'OK  ' if ok else 'FAIL'} {reason:18s} score {best.score:.3f} "
                      f"view {best.view} px {best.pixel} n_z {best.normal[2]:.2f} target {a.target} "
                      f"first hit {a.first_hit} at {np.round(best.position, 3)}", flush=True)
            if ok:
                remove_held(world)
            else:
                failed.append(np.asarray(best.position, float))
            go_home(world)
            world.step(120)  # let what was disturbed settle before the next capture
    finally:
        world.close()
    return attempts


def summarise(label: str, attempts: list[Attempt]) -> float:
    """Print successes / attempts and the failure reasons; return the rate."""
    tried = [a for a in attempts if a.reason != "no-proposal"]
    ok = sum(a.success for a in tried)
    rate = ok / len(tried) if tried else 0.0
    reasons = Counter(a.reason for a in tried if not a.success)
    stopped = sum(a.reason == "no-proposal" for a in attempts)
    tail = f"; {stopped} scene(s) ran out of proposals" if stopped else ""
    print(f"{label}: {ok}/{len(tried)} = {rate:.2f}  failures: {dict(reasons.most_common())}{tail}", flush=True)
    return rate


def _scene_job(job: tuple[int, int, int, str, bool, dict]) -> tuple[list[Attempt], list[float]]:
    """One scene in one mode (a top-level function, so that a process pool can run it)."""
    seed, objects, picks, mode, verbose, settings = job
    rescore = None
    if mode == "rescored":
        from functools import partial

        from perception.suction_quality import seal_quality
        rescore = partial(seal_quality, **settings)
    timings: list[float] = []
    return run_scene(seed, objects, picks, rescore, timings, verbose), timings


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="100-104", help="e.g. 100-104 or 200,201")
    ap.add_argument("--objects", type=int, default=20)
    ap.add_argument("--picks", type=int, default=10, help="attempts per scene")
    ap.add_argument("--mode", choices=("both", "baseline", "rescored"), default="both")
    ap.add_argument("--jobs", type=int, default=1, help="scenes run in parallel processes")
    ap.add_argument("--verbose", action="store_true", help="one line per attempt")
    ap.add_argument("--setting", action="append", default=[], metavar="NAME=VALUE",
                    help="a seal_quality setting, e.g. keep_rejected=True (repeatable)")
    args = ap.parse_args(argv)
    import ast
    settings = {k: ast.literal_eval(v) for k, v in (item.split("=", 1) for item in args.setting)}
    seeds = parse_seeds(args.seeds)
    modes = ["baseline", "rescored"] if args.mode == "both" else [args.mode]
    jobs = [(seed, args.objects, args.picks, mode, args.verbose, settings) for mode in modes for seed in seeds]
    if args.jobs > 1:
        from multiprocessing import get_context
        with get_context("spawn").Pool(args.jobs) as pool:
            results = pool.map(_scene_job, jobs, chunksize=1)
    else:
        results = [_scene_job(job) for job in jobs]
    print(f"{args.objects} objects per scene, {args.picks} picks, seeds {args.seeds}"
          + (f", settings {settings}" if settings else ""))
    rates = {}
    for mode in modes:
        all_attempts: list[Attempt] = []
        timings: list[float] = []
        for job, (att, ts) in zip(jobs, results):
            if job[3] == mode:
                summarise(f"{mode:9s} seed {job[0]}", att)
                all_attempts.extend(att)
                timings.extend(ts)
        rates[mode] = summarise(f"{mode:9s} all seeds", all_attempts)
        if timings:
            ms = 1000 * np.asarray(timings)
            print(f"{mode:9s} seal_quality per view: median {np.median(ms):.1f} ms "
                  f"[p10 {np.percentile(ms, 10):.1f}, p90 {np.percentile(ms, 90):.1f}] over {ms.size} views")
    if "rescored" in rates:
        verdict = "meets" if rates["rescored"] >= TARGET else "MISSES"
        print(f"rescored top-1 success {rates['rescored']:.2f}: {verdict} the {TARGET:.2f} target")
        return 0 if rates["rescored"] >= TARGET else 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
