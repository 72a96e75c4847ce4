"""Make a data set: scenes in parallel worker processes, each with its own pybullet client.

Each scene is made by `generate_scene` from its `SceneJob` alone (its seed derived from
the base seed, the split and its index), and writes only its own files, so the data set
does not depend on the number of workers or the order scenes finish in. Workers are
started with "spawn": a fresh interpreter, a fresh pybullet DIRECT client per scene.
"""
from __future__ import annotations

import multiprocessing
import shutil
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.datagen.config import BIN, SPLIT_POOL, SPLITS, DatagenConfig, SceneJob, scene_jobs
from sim.datagen.grasp_trials import run_grasp_trials
from sim.datagen.scene import build_scene
from sim.datagen.suction_trials import label_image, run_suction_trials, seal_labels
from sim.datagen.writer import (FORMAT, SCENE_FOLDERS, SCENE_LIST, VIEW_FOLDERS, update_dataset_file, write_json,
                                write_label, write_scene_list, write_view)
from sim.objects import pool_indices
from sim.pb import p

#: Offset of the trial-sampling stream from the scene's seed (objects and drops use the seed itself).
_TRIAL_STREAM = 1


@dataclass(frozen=True)
class SceneSummary:
    """What one scene holds, for progress lines and totals (wall time is not written to any file)."""

    split: str
    scene: str
    split_dir: str
    objects: int
    suction_trials: int
    suction_good: int
    grasp_trials: int
    grasp_good: int
    seconds: float


def _object_records(scene) -> list[dict]:
    out = []
    for spec in scene.objects:
        body = scene.world.body_of(spec.name)
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=scene.world.client)
        stem = Path(spec.urdf).stem
        source = {"urdf_index": int(stem)} if stem.isdigit() else {"arc_item": spec.name}  # a blob or an ARC item
        out.append({"name": spec.name, **source, "mass": spec.mass,
                    "porous": spec.porous, "known": spec.known, "scale": spec.scale, "body": body,
                    "position": list(pos), "orientation": list(orn)})
    return out


def generate_scene(job: SceneJob) -> SceneSummary:
    """Build, try and write one scene (views, suction labels, grasp labels, scene file)."""
    t0 = time.perf_counter()
    cfg = job.config
    split_dir = Path(job.out) / job.split
    sid = job.scene_id
    scene = build_scene(job)
    try:
        rng = np.random.default_rng([job.seed, _TRIAL_STREAM])
        objects = _object_records(scene)
        names = {o["body"]: o["name"] for o in objects}
        stride = 2 * cfg.label_radius_px + 1
        suction, views = [], []
        for i, cap in enumerate(scene.captures):
            trials = run_suction_trials(scene, i, cfg.suction_trials, stride, rng)
            sample = f"{sid}-{i}"
            write_view(split_dir, sample, cap.color, cap.depth, cap.background_color, cap.background_depth,
                       cap.K, cap.cam_to_world, label_image(cap, trials, cfg.label_radius_px))
            if cfg.seal_label_stride:
                write_label(split_dir / "label-seal" / f"{sample}.png", seal_labels(scene, i, cfg.seal_label_stride))
            views.append({"sample": sample, "camera": cap.camera})
            suction += [{"sample": sample, "pixel": list(t.pixel), "point": t.point, "normal": t.normal,
                         "good": t.good, "reason": t.reason, "object": names[t.body]} for t in trials]
        grasps = run_grasp_trials(scene, cfg.grasp_trials, cfg.grasp_width, rng, cfg.grasp_candidate_trials)
        grasp_records = [{"pixel": list(g.pixel), "angle": g.angle, "width": g.width, "good": g.good,
                          "reason": g.reason, "object": names.get(g.body) if g.body is not None else None,
                          **({"sampler": g.sampler} if g.sampler != "uniform" else {})}
                         for g in grasps]
        grid = scene.grid.as_dict()
        write_json(split_dir / "grasp-label" / f"{sid}.json", {
            "format": FORMAT, "scene": sid, "heightmap": grid, "grasps": grasp_records})
        write_json(split_dir / "scene" / f"{sid}.json", {
            "format": FORMAT, "scene": sid, "split": job.split, "seed": job.seed, "pool": job.pool,
            "bin": {"center": list(BIN.center), "size": list(BIN.size), "wall_height": BIN.wall_height},
            "heightmap": grid, "views": views, "objects": [{k: v for k, v in o.items() if k != "body"} for o in objects],
            "suction_trials": suction})
    finally:
        scene.close()
    return SceneSummary(job.split, sid, str(split_dir), len(objects), len(suction), sum(t["good"] for t in suction),
                        len(grasps), sum(g.good for g in grasps), time.perf_counter() - t0)



def _prepare_split(root: Path, split: str, overwrite: bool) -> None:
    """An empty split folder; an existing one with scenes in it only goes with `overwrite`."""
    split_dir = root / split
    ours = (split_dir / SCENE_LIST).is_file() or (split_dir / "scene").is_dir()
    if split_dir.exists() and any(split_dir.iterdir()):
        if not overwrite:
            raise FileExistsError(f"{split_dir} already holds files; pass overwrite (--overwrite) to replace it")
        if not ours:
            raise FileExistsError(f"{split_dir} is not a data-set split folder (no {SCENE_LIST}, no scene/); "
                                  "not removing it")
        shutil.rmtree(split_dir)
    for folder in VIEW_FOLDERS + SCENE_FOLDERS:
        (split_dir / folder).mkdir(parents=True, exist_ok=True)


def generate(out: str | Path, splits: list[str], scenes: int, seed: int, config: DatagenConfig, workers: int = 1,
             on_scene: Callable[[SceneSummary], None] | None = None, overwrite: bool = False,
             ray_address: str | None = None) -> list[SceneSummary]:
    """Make `scenes` scenes of each split under `out`; -> their summaries in scene order.

    `on_scene` is called in this process as each scene is written (in the order they
    finish): progress lines, and work that belongs outside `sim` (the heightmaps).
    `workers` > 1 makes scenes in that many processes; `ray_address` makes each scene a
    Ray task instead (sim.datagen.ray_engine; "local" starts Ray here with `workers`
    CPUs). The files are the same either way.
    """
    for split in splits:
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    if scenes < 0 or workers < 1:
        raise ValueError(f"expected scenes >= 0 and workers >= 1, got {scenes} and {workers}")
    root = Path(out)
    for split in splits:
        _prepare_split(root, split, overwrite)
    jobs = scene_jobs(str(root), list(splits), scenes, seed, config)
    done: list[SceneSummary] = []

    def finished(summary: SceneSummary) -> None:
        done.append(summary)
        if on_scene is not None:
            on_scene(summary)

    if ray_address is not None:
        from sim.datagen.ray_engine import run_on_ray

        run_on_ray(jobs, ray_address, generate_scene, finished, num_cpus=workers)
    elif workers == 1 or len(jobs) <= 1:
        for job in jobs:
            finished(generate_scene(job))
    else:
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=context) as pool:
            pending = {pool.submit(generate_scene, job) for job in jobs}
            try:
                while pending:
                    ready, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for future in ready:
                        finished(future.result())  # a worker's exception is raised here
            except BaseException:
                for future in pending:
                    future.cancel()
                raise
    for split in splits:
        listed = write_scene_list(root / split)
        update_dataset_file(root, split, {
            "seed": int(seed), "scenes": len(listed), "pool": SPLIT_POOL[split],
            "pool_indices": "even random_urdfs indices" if SPLIT_POOL[split] == "known" else "odd random_urdfs indices",
            "pool_size": len(pool_indices(SPLIT_POOL[split])), "config": config.as_dict()})
    return sorted(done, key=lambda s: (SPLITS.index(s.split), s.scene))
