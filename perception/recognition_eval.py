"""Recognition benchmark: the paper's Table 3 layout on a `pickfirst.recognition/1` data set.

Each test sample is a held object seen by every recognition camera. A method gives a
distance from the observed views to every catalog item; the benchmark scores its top-1
answer among all the catalog items the split's candidates hold (for the test split:
the 40 ARC items, most of them not the held one), visual only and with the weight (the
item's true weight plus the noise of a scale delta, `weight_sigma_g`, as two readings of
a 1 g scale). Columns, as the paper's Table 3: accuracy of telling known from novel
(the answer's own known flag for a method without a recollection stage), top-1 on
known items, on novel items, and on both ("mixed").

Segmentation and matching are the tree's own (`perception.recognition.held_view_distances`:
`perception.held.held_object_mask` from depth and the tool centre point, at least
`MIN_OBJECT_PIXELS` pixels per view, the smallest distance over the views).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from perception.errors import PerceptionInputError
from perception.recognition import ProductIndex, held_view_distances, identify
from perception.types import CameraView

FORMAT = "pickfirst.recognition/1"


@dataclass(frozen=True)
class CatalogItem:
    name: str
    weight: float
    known: bool
    source: str
    images: list[np.ndarray]


@dataclass(frozen=True)
class Sample:
    id: str
    item: str
    known: bool
    weight: float
    tcp: np.ndarray
    views: list[CameraView]


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise PerceptionInputError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    except json.JSONDecodeError as exc:
        raise PerceptionInputError(f"{path}: not valid JSON: {exc}") from exc


def _read_image(path: Path, flags: int) -> np.ndarray:
    img = cv2.imread(str(path), flags)
    if img is None:
        raise PerceptionInputError(f"{path}: missing or not a readable image")
    return img


def load_catalog(data: str | Path) -> list[CatalogItem]:
    data = Path(data)
    meta = _read_json(data / "dataset.json")
    if meta.get("format") != FORMAT:
        raise PerceptionInputError(f"{data / 'dataset.json'}: format {meta.get('format')!r}, expected {FORMAT!r}")
    out = []
    for entry in _read_json(data / "products" / "catalog.json"):
        folder = data / "products" / entry["name"]
        images = [cv2.cvtColor(_read_image(folder / f"{k}.png", cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
                  for k in range(int(entry["images"]))]
        out.append(CatalogItem(entry["name"], float(entry["weight"]), bool(entry["known"]), entry["source"], images))
    return out


def load_samples(data: str | Path, split: str) -> list[Sample]:
    data = Path(data)
    cams = {c["name"]: c for c in _read_json(data / "cameras.json")}
    out = []
    for s in _read_json(data / split / "samples.json"):
        views = []
        for name in s["views"]:
            cam = cams[name]
            base = data / split / s["id"]
            color = cv2.cvtColor(_read_image(base / f"{name}.color.png", cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
            depth = _read_image(base / f"{name}.depth.png", cv2.IMREAD_UNCHANGED).astype(np.float32) / 10000.0
            views.append(CameraView(color, depth, np.asarray(cam["K"], float), np.asarray(cam["cam_to_world"], float)))
        out.append(Sample(s["id"], s["item"], bool(s["known"]), float(s["weight"]), np.asarray(s["tcp"], float), views))
    return out


def colour_distances(index: ProductIndex, sample: Sample) -> dict[str, float]:
    """The tree's colour matcher: per item, the smallest distance over the sample's views."""
    out: dict[str, float] = {}
    held_view_distances(index, sample.views, sample.tcp, out)
    return out


def table3(data: str | Path, split: str = "test", weight_sigma_g: float = 1.4, seed: int = 0) -> dict:
    """The colour matcher's rows (visual only, and with the weight) in Table 3's layout."""
    catalog = load_catalog(data)
    samples = load_samples(data, split)
    wanted = {s.item for s in samples}
    candidates = [c for c in catalog if c.source == "arc"] if split == "test" else \
        [c for c in catalog if c.name in wanted]
    known_flag = {c.name: c.known for c in candidates}
    masses = {c.name: c.weight for c in candidates}
    index = ProductIndex([(c.name, c.images) for c in candidates])
    rng = np.random.default_rng(seed)
    rows = {"colour histogram": [], "colour histogram + weight": []}
    unseen = 0
    for s in samples:
        dist = colour_distances(index, s)
        if not dist:
            unseen += 1
        measured = s.weight + rng.normal(0.0, weight_sigma_g / 1000.0)
        visual = identify(dist, None, None) if dist else None
        fused = identify(dist, measured, masses)
        rows["colour histogram"].append(visual.name if visual is not None else None)
        rows["colour histogram + weight"].append(fused.name)
    table = {"split": split, "samples": len(samples), "candidates": len(candidates),
             "samples_without_a_view": unseen, "weight_sigma_g": weight_sigma_g, "rows": {}}
    truth = [s.item for s in samples]
    known = np.array([s.known for s in samples])
    for method, answers in rows.items():
        right = np.array([a == t for a, t in zip(answers, truth)])
        said_known = np.array([known_flag.get(a, False) if a is not None else False for a in answers])
        table["rows"][method] = {
            "known_vs_novel": _pct(said_known == known),
            "known": _pct(right[known]),
            "novel": _pct(right[~known]),
            "mixed": _pct(right),
            "counts": {"known": [int(right[known].sum()), int(known.sum())],
                       "novel": [int(right[~known].sum()), int((~known).sum())]},
        }
    return table


def _pct(values: np.ndarray) -> float | None:
    return None if len(values) == 0 else round(100.0 * float(np.mean(values)), 1)


def markdown(table: dict) -> str:
    lines = ["| Method | K vs N | Known | Novel | Mixed |", "|---|---:|---:|---:|---:|"]
    fmt = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
    for method, r in table["rows"].items():
        lines.append(f"| {method} | {fmt(r['known_vs_novel'])} | {fmt(r['known'])} | {fmt(r['novel'])} | {fmt(r['mixed'])} |")
    lines.append("")
    lines.append(f"{table['samples']} {table['split']} samples against {table['candidates']} catalog items"
                 f" ({table['samples_without_a_view']} with no usable view); weight: true weight + "
                 f"N(0, {table['weight_sigma_g']} g).")
    return "\n".join(lines)
