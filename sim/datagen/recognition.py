"""A recognition data set: held objects seen by the recognition station, and the catalog.

Layout (format `pickfirst.recognition/1`, docs/recognition-data.md):

    DIR/dataset.json                  format, splits, per-split sample counts, settings
    DIR/cameras.json                  the station's cameras: name, K (3x3), cam_to_world (4x4), size
    DIR/products/catalog.json         every catalog item: name, weight (kg), known, source ("arc" or "pool"), images
    DIR/products/<item>/<k>.png       its product images: the real photo (ARC items) and studio renders
    DIR/<split>/samples.json          per sample: id, item, known, weight, grasp ("suction"), tcp [x, y, z]
    DIR/<split>/<id>/<camera>.color.png, <camera>.depth.png (16-bit, 0.1 mm, 0 = missing)

Splits: `train` holds known ARC items and the generated pool (`sim.product_pool`);
`test` holds the 40 ARC items, known and novel. No novel ARC item appears in any train
output, products included: `products/` lists the pool and every ARC item, and a
trainer must take only the items its split's samples name (`catalog.json` says which
are novel).

Each sample is one item held by the suction cup at a random spot of its upper surface
in a random orientation, at the station's presentation point, seen by every station
camera under a light from a random direction (below the object, as the station's),
through the cameras' sensor model (`sim.sensors.rgbd_sensor`). Deterministic per seed.
"""
from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sim.arc_items import ItemSet, item_spec, read_items
from sim.layout import CameraSpec, RecognitionStation
from sim.objects import ObjectSpec
from sim.pb import p
from sim.product_images import studio_images
from sim.product_pool import pool_product
from sim.render import cam_to_world, intrinsics_matrix, render
from sim.sensors import rgbd_sensor
from sim.hinged import body_aabb
from sim.world import apply_look

FORMAT = "pickfirst.recognition/1"
SPLITS = ("train", "test")
ROD_RADIUS = 0.012  # the suction tool seen from below, as the cell's effector
ROD_LENGTH = 0.34


@dataclass(frozen=True)
class RecognitionConfig:
    samples_per_item: int = 4
    pool_items: int = 200
    known_samples_per_item: int | None = None  # train split, ARC items: this many instead (None: samples_per_item)
    image_size: int = 160  # product images
    seed: int = 0

    def __post_init__(self) -> None:
        if self.samples_per_item < 1:
            raise ValueError(f"samples_per_item must be >= 1, got {self.samples_per_item}")
        if self.known_samples_per_item is not None and self.known_samples_per_item < 1:
            raise ValueError(f"known_samples_per_item must be >= 1, got {self.known_samples_per_item}")
        if self.pool_items < 0:
            raise ValueError(f"pool_items must be >= 0, got {self.pool_items}")


def split_items(items: ItemSet, split: str, pool_items: int) -> list[tuple[ObjectSpec, str]]:
    """(spec, source) of a split's items: train = known ARC + pool, test = all ARC."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    arc = [(item_spec(i), "arc") for i in items if split == "test" or i.known]
    pool = [(pool_product(k), "pool") for k in range(pool_items)] if split == "train" else []
    return arc + pool


def generate(out: str | Path, splits: list[str], config: RecognitionConfig, items: ItemSet | None = None,
             overwrite: bool = False, progress: Callable[[str], None] | None = None) -> dict:
    """Write the data set; returns what `dataset.json` holds."""
    out = Path(out)
    items = items if items is not None else read_items()
    for split in splits:
        if (out / split).exists() and any((out / split).iterdir()):
            if not overwrite:
                raise FileExistsError(f"{out / split} holds files (use --overwrite to replace them)")
            shutil.rmtree(out / split)
    out.mkdir(parents=True, exist_ok=True)
    station = RecognitionStation()
    cams = station.cameras()
    _write_json(out / "cameras.json", [{"name": c.name, "width": c.width, "height": c.height,
                                        "K": intrinsics_matrix(c).tolist(), "cam_to_world": cam_to_world(c).tolist()}
                                       for c in cams])
    per_split = {s: split_items(items, s, config.pool_items) for s in splits}
    catalog: dict[str, dict] = {}
    products = out / "products"
    for split in splits:
        for spec, source in per_split[split]:
            if spec.name in catalog:
                continue
            images = studio_images(spec, config.image_size)
            folder = products / spec.name
            folder.mkdir(parents=True, exist_ok=True)
            for k, img in enumerate(images):
                cv2.imwrite(str(folder / f"{k}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
            catalog[spec.name] = {"name": spec.name, "weight": spec.mass, "known": spec.known, "source": source,
                                  "images": len(images)}
    old = products / "catalog.json"
    if old.exists():  # a second call for another split keeps what the first listed
        for entry in json.loads(old.read_text()):
            catalog.setdefault(entry["name"], entry)
    _write_json(old, sorted(catalog.values(), key=lambda e: e["name"]))
    counts = {}
    for split in splits:
        samples = []
        rng = np.random.default_rng([config.seed, SPLITS.index(split)])
        for n, (spec, source) in enumerate(per_split[split]):
            count = config.samples_per_item
            if split == "train" and source == "arc" and config.known_samples_per_item is not None:
                count = config.known_samples_per_item
            samples += _item_samples(out / split, spec, cams, station, rng, count, len(samples))
            if progress:
                progress(f"recognition {split}: {spec.name} [{n + 1}/{len(per_split[split])}]")
        _write_json(out / split / "samples.json", samples)
        counts[split] = len(samples)
    meta_path = out / "dataset.json"
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {"format": FORMAT, "splits": {}}
    meta["splits"].update(counts)
    meta["settings"] = {"samples_per_item": config.samples_per_item, "pool_items": config.pool_items,
                        "known_samples_per_item": config.known_samples_per_item,
                        "image_size": config.image_size, "seed": config.seed}
    _write_json(meta_path, meta)
    return meta


def _item_samples(split_dir: Path, spec: ObjectSpec, cams: list[CameraSpec], station: RecognitionStation,
                  rng: np.random.Generator, count: int, first_id: int) -> list[dict]:
    client = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(spec.urdf, [0, 0, 0], physicsClientId=client)
        apply_look(client, body, spec, {})
        tcp = np.asarray(station.present_point, dtype=float)
        rod_vis = p.createVisualShape(p.GEOM_CYLINDER, radius=ROD_RADIUS, length=ROD_LENGTH,
                                      rgbaColor=[0.2, 0.2, 0.22, 1], physicsClientId=client)
        p.createMultiBody(0, -1, rod_vis, basePosition=(tcp + [0, 0, ROD_LENGTH / 2]).tolist(), physicsClientId=client)
        out = []
        for k in range(count):
            _hold_at(client, body, tcp, rng)
            sid = f"{first_id + k:06d}"
            folder = split_dir / sid
            folder.mkdir(parents=True, exist_ok=True)
            light = rng.normal(0.0, 1.0, 3)
            light[2] = -abs(light[2]) - 0.3  # from below, as the station lights it
            for cam in cams:
                color, depth = render(client, cam, light_direction=tuple(light))
                color, depth = rgbd_sensor(color, depth, None, rng)
                cv2.imwrite(str(folder / f"{cam.name}.color.png"), cv2.cvtColor(color, cv2.COLOR_RGB2BGR))
                cv2.imwrite(str(folder / f"{cam.name}.depth.png"), np.round(depth * 10000).clip(0, 65535).astype(np.uint16))
            out.append({"id": sid, "item": spec.name, "known": spec.known, "weight": spec.mass, "grasp": "suction",
                        "tcp": tcp.tolist(), "views": [c.name for c in cams]})
        return out
    finally:
        p.disconnect(client)


def _hold_at(client: int, body: int, tcp: np.ndarray, rng: np.random.Generator) -> None:
    """Turn the body at random and hang it from `tcp` by a random spot of its upper surface."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    p.resetBasePositionAndOrientation(body, [0, 0, 0], q.tolist(), physicsClientId=client)
    lo, hi = body_aabb(client, body)
    for _ in range(30):
        x, y = lo[:2] + (0.2 + 0.6 * rng.random(2)) * (hi[:2] - lo[:2])
        hit = p.rayTest([x, y, hi[2] + 0.05], [x, y, lo[2] - 0.05], physicsClientId=client)[0]
        if hit[0] == body:
            break
    else:  # no surface found under the sampled spots: hold it by its top centre
        hit = (body, -1, 0.0, [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2]], [0, 0, 1])
    offset = tcp - np.asarray(hit[3]) - np.array([0.0, 0.0, 0.001])
    p.resetBasePositionAndOrientation(body, offset.tolist(), q.tolist(), physicsClientId=client)


def _write_json(path: Path, data) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1) + "\n")
