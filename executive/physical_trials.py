"""The physical column of `pickfirst eval affordances`: each method's picks, tried in the cell.

Labels say how a method ranks the spots someone tried; trying says whether what the method
picks works. For every scene of a data-set split this rebuilds the settled scene in the
pybullet cell from its seed (`sim.datagen.scene.build_scene`, checked against the saved
views), runs every method on the *saved* images, and executes each method's top-1 and
top-`k` spaced proposals there, every attempt from the settled scene
(`sim.datagen.suction_trials.try_suction`, `sim.datagen.grasp_trials.try_grasp`: the same
trials that made the labels). A method sees only the images; the simulator is the judge.

Suction methods, per view: the normal-variance baseline's map (`suction_affordance`), the
same proposals re-scored by the seal check (`seal_quality`, as the stow tree does), and a
trained suction FCN. Grasp methods, per heightmap (fused from the saved views): the grasp
baseline and a trained grasp FCN re-scoring the same feasible grasps; grasp down only (the
trials have no flush grasp). An attempt is executed where the method says, with its point,
normal, angle and height estimate; a suction spot on something that is not an object (the
bin) fails without a try.

This module drives the simulator itself, as `executive.commands.sim` does: the dependency
rule allows it (docs/architecture.md).
"""
from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from perception.dataset import check_split, fuse_scene_heightmap, read_scene, read_view_sample
from perception.grasp import grasp_affordance, grasp_proposals
from perception.heightmap import foreground_mask
from perception.suction import suction_affordance, suction_proposals
from perception.suction_quality import seal_quality
from sim.datagen.config import DatagenConfig, SceneJob
from sim.datagen.grasp_trials import CLEARANCE, REACH, try_grasp
from sim.datagen.scene import build_scene
from sim.datagen.suction_trials import try_suction
from sim.datagen.writer import DATASET_FILE

SUCTION_BASELINE = "suction baseline (normal variance)"
SUCTION_RESCORED = "suction baseline + seal check (the tree's proposals)"
GRASP_BASELINE = "grasp baseline"
#: Suction spots at least this far apart (pixels), as the stow tree spaces them.
SUCTION_SPACING_PX = 12
#: Grasp centres at least this far apart (cells, 2 cm).
GRASP_SPACING_CELLS = 10
#: The jaws open this much wider than a proposal's opening (trees.context.MotionSettings.grasp_margin).
GRASP_MARGIN = 0.02
#: Saved depth is 0.1 mm steps: a rebuilt scene's depth must agree within this.
REBUILD_TOLERANCE_M = 2e-4


@dataclass
class Tries:
    """Attempts and successes of one method: top-1 and top-k, pooled over the split."""

    top1: list[int] = field(default_factory=lambda: [0, 0])  # [successes, attempts]
    topk: list[int] = field(default_factory=lambda: [0, 0])

    def add(self, verdicts: list[bool]) -> None:
        if verdicts:
            self.top1[0] += int(verdicts[0])
            self.top1[1] += 1
        self.topk[0] += sum(verdicts)
        self.topk[1] += len(verdicts)

    @staticmethod
    def rate(pair: list[int]) -> float | None:
        return 100.0 * pair[0] / pair[1] if pair[1] else None


@dataclass
class PhysicalEvaluation:
    split: str
    k: int
    suction: dict[str, Tries] = field(default_factory=dict)
    grasp: dict[str, Tries] = field(default_factory=dict)
    scenes: int = 0
    views: int = 0
    seconds: float = 0.0

    def as_dict(self) -> dict:
        def rows(d: dict[str, Tries]) -> dict:
            return {m: {"top1": {"good": t.top1[0], "tried": t.top1[1], "success": Tries.rate(t.top1)},
                        f"top{self.k}": {"good": t.topk[0], "tried": t.topk[1], "success": Tries.rate(t.topk)}}
                    for m, t in d.items()}
        return {"split": self.split, "scenes": self.scenes, "views": self.views, "k": self.k,
                "suction": rows(self.suction), "grasp": rows(self.grasp)}

    def markdown(self) -> str:
        lines = [f"| Method (physical trials) | top-1 success | top-{self.k} success |", "|---|---:|---:|"]

        def cell(pair: list[int]) -> str:
            r = Tries.rate(pair)
            return "-" if r is None else f"{r:.1f} ({pair[0]}/{pair[1]})"
        for d in (self.suction, self.grasp):
            for m, t in d.items():
                lines.append(f"| {m} | {cell(t.top1)} | {cell(t.topk)} |")
        return "\n".join(lines) + "\n"


def physical_trials(root: str | Path, split: str = "test", *, suction_net=None, grasp_net=None, k: int = 5,
                    progress: Callable[[str], None] | None = None, scenes: int | None = None) -> PhysicalEvaluation:
    """Try every method's top-1 and top-`k` proposals on the split's scenes (the first
    `scenes` of them, if given). `suction_net` / `grasp_net`: perception.affordance_model
    SuctionNet / GraspNet, rows of their own."""
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    t0 = time.perf_counter()
    root = Path(root)
    folder, ids = check_split(root, split)
    config = _config(root, split)
    ev = PhysicalEvaluation(split, k)
    for name in [SUCTION_BASELINE, SUCTION_RESCORED] + ([_row("suction", suction_net)] if suction_net else []):
        ev.suction[name] = Tries()
    for name in [GRASP_BASELINE] + ([_row("grasp", grasp_net)] if grasp_net else []):
        ev.grasp[name] = Tries()
    for n, scene_id in enumerate(ids[:scenes] if scenes is not None else ids, 1):
        info = read_scene(folder, scene_id)
        record = json.loads(info.path.read_text(encoding="utf-8"))
        job = SceneJob(str(root), split, int(scene_id), int(record["seed"]), config)
        scene = build_scene(job)
        try:
            samples = [read_view_sample(folder, s) for s in info.samples]
            _check_rebuilt(scene, samples, scene_id)
            views = [s.view for s in samples]
            for i, s in enumerate(samples):
                for method, props in _suction_picks(s.view, s.background, views, i, info.bounds, k, suction_net).items():
                    seg = scene.captures[i].segmentation
                    ev.suction[method].add([_try_suction(scene, seg, p) for p in props])
                ev.views += 1
            heightmap = fuse_scene_heightmap(folder, info)
            for method, props in _grasp_picks(heightmap, k, grasp_net).items():
                ev.grasp[method].add([_try_grasp(scene, heightmap, p, config.grasp_width) for p in props])
        finally:
            scene.close()
        ev.scenes += 1
        if progress is not None:
            progress(f"physical {split}/{scene_id}: {len(samples)} views tried [{n}/{len(ids)}]")
    ev.seconds = time.perf_counter() - t0
    return ev


def _row(kind: str, net) -> str:
    return f"{kind} FCN ({Path(net.source).name})"


def _config(root: Path, split: str) -> DatagenConfig:
    path = root / DATASET_FILE
    data = json.loads(path.read_text(encoding="utf-8"))
    try:
        raw = data["splits"][split]["config"]
    except KeyError:
        raise ValueError(f"{path}: no config for split {split!r}") from None
    return DatagenConfig.from_dict(raw)


def _check_rebuilt(scene, samples, scene_id: str) -> None:
    """The rebuilt scene must be the saved one: else the trials judge another scene."""
    for cap, s in zip(scene.captures, samples):
        diff = float(np.abs(cap.depth.astype(np.float64) - s.view.depth).max())
        if diff > REBUILD_TOLERANCE_M:
            raise ValueError(f"scene {scene_id}: rebuilt from its seed it differs from the saved views by up to "
                             f"{diff * 1000:.1f} mm of depth (another pybullet build or data-set version?)")


def _suction_picks(view, background, views, index, bounds, k, net) -> dict[str, list]:
    """Each suction method's top-k spaced proposals on one view, best first."""
    fg = foreground_mask(view, background) & (view.depth > 0)
    spacing = {"max_proposals": 100, "min_distance_px": SUCTION_SPACING_PX, "bounds": bounds,
               "peaks_only": False, "view_index": index}
    smap = suction_affordance(view, foreground=fg)  # the background's mask, not computed twice
    ranked = suction_proposals(smap, **spacing)
    others = [v for j, v in enumerate(views) if j != index]
    rescored = seal_quality(view, ranked, fg, context_views=others, keep_rejected=True)
    out = {SUCTION_BASELINE: ranked[:k], SUCTION_RESCORED: rescored[:k]}
    if net is not None:
        out[_row("suction", net)] = suction_proposals(net.maps([view], [fg])[0], **spacing)[:k]
    return out


def _grasp_picks(heightmap, k, net) -> dict[str, list]:
    """Each grasp method's top-k spaced grasp-down proposals, best first."""
    gmap = grasp_affordance(heightmap)
    spacing = {"max_proposals": k, "min_distance_px": GRASP_SPACING_CELLS, "include_flush": False}
    out = {GRASP_BASELINE: grasp_proposals(gmap, **spacing)}
    if net is not None:
        out[_row("grasp", net)] = grasp_proposals(net.rescore(gmap), **spacing)
    return out


def _try_suction(scene, segmentation: np.ndarray, prop) -> bool:
    u, v = prop.pixel
    body = int(segmentation[v, u])
    if body not in scene.object_bodies():
        return False  # the method picked the bin
    good, _ = try_suction(scene, body, np.asarray(prop.position, float), np.asarray(prop.normal, float))
    return bool(good)


def _try_grasp(scene, heightmap, prop, stroke: float) -> bool:
    col, row = prop.pixel
    reach = int(np.ceil(REACH / heightmap.resolution))
    near = heightmap.height[max(0, row - reach):row + reach + 1, max(0, col - reach):col + reach + 1]
    z0 = heightmap.bounds.z[0]
    clear_z = z0 + float(near.max()) + CLEARANCE
    width = min(float(prop.width) + GRASP_MARGIN, stroke)
    good, _, _ = try_grasp(scene, float(prop.position[0]), float(prop.position[1]), float(prop.angle), width,
                           float(prop.position[2]) - z0, clear_z)
    return bool(good)
