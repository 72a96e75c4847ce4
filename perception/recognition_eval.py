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
`MIN_OBJECT_PIXELS` pixels per view, the smallest distance over the views). Trained
model files (`models`) add their rows after the colour matcher's (`MODEL_ROWS`: a
two-stage file gives its N-net, its K-net and both stages), through
`perception.recognition_model.LearnedRecognizer`, as the tree uses them.
"""
from __future__ import annotations

import json
from collections.abc import Collection, Iterator, Sequence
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
    return list(iter_samples(data, split))


def iter_samples(data: str | Path, split: str, only: Collection[int] | None = None) -> Iterator[Sample]:
    """The split's samples one at a time (a train split's images do not fit in memory);
    `only`: just the samples at these positions of `samples.json`, in its order."""
    data = Path(data)
    cams = {c["name"]: c for c in _read_json(data / "cameras.json")}
    wanted = None if only is None else {int(k) for k in only}
    for k, s in enumerate(_read_json(data / split / "samples.json")):
        if wanted is not None and k not in wanted:
            continue
        views = []
        for name in s["views"]:
            cam = cams[name]
            base = data / split / s["id"]
            color = cv2.cvtColor(_read_image(base / f"{name}.color.png", cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
            depth = _read_image(base / f"{name}.depth.png", cv2.IMREAD_UNCHANGED).astype(np.float32) / 10000.0
            views.append(CameraView(color, depth, np.asarray(cam["K"], float), np.asarray(cam["cam_to_world"], float)))
        yield Sample(s["id"], s["item"], bool(s["known"]), float(s["weight"]), np.asarray(s["tcp"], float), views)


def colour_distances(index: ProductIndex, sample: Sample) -> dict[str, float]:
    """The tree's colour matcher: per item, the smallest distance over the sample's views."""
    out: dict[str, float] = {}
    held_view_distances(index, sample.views, sample.tcp, out)
    return out


#: Row names of each trained method, in the paper's Table 3 order (a two-stage file gives three rows).
MODEL_ROWS = {
    "nn": [("n", "Nearest neighbour (frozen features)")],
    "siamese": [("n", "Siamese (shared weights)")],
    "two-stream": [("n", "Two-stream")],
    "ge": [("n", "Two-stream + GE")],
    "n-net": [("n", "Two-stream + GE + MP (N-net)")],
    "k-net": [("n", "N-net + AC (K-net)")],
    "two-stage": [("n", "Two-stream + GE + MP (N-net)"), ("k", "N-net + AC (K-net)"),
                  (None, "Two-stage K-net + N-net")],
}
#: Added to a row's name for a model file's answers fused with the colour matcher's
#: (`perception.recognition_fusion`; only models that carry a colour temperature).
COLOUR_ROW = " + colour"


def table3(data: str | Path, split: str = "test", weight_sigma_g: float = 1.4, seed: int = 0,
           models: Sequence[str | Path] = (), device: str = "cpu") -> dict:
    """Table 3's rows on the split: the colour matcher, then each model file's rows;
    every row visual only and with the weight."""
    from perception.object_crops import held_crops
    from perception.recognition_model import LearnedRecognizer, load_model_record

    catalog = load_catalog(data)
    meta = _read_json(Path(data) / split / "samples.json")
    wanted = {s["item"] for s in meta}
    candidates = [c for c in catalog if c.source == "arc"] if split == "test" else \
        [c for c in catalog if c.name in wanted]
    known_flag = {c.name: c.known for c in candidates}
    masses = {c.name: c.weight for c in candidates}
    items = [(c.name, c.images) for c in candidates]
    index = ProductIndex(items)
    learned: list[tuple[str, LearnedRecognizer]] = []
    for path in models:
        record = load_model_record(path)
        for key, label in MODEL_ROWS[record["method"]]:
            rec = LearnedRecognizer(_only_net(record, key), device, str(path))
            rec.index(items)
            learned.append((label, rec))
    with_colour = [(label + COLOUR_ROW, rec) for label, rec in learned if rec.fuses_colour]
    rng = np.random.default_rng(seed)
    rows: dict[str, list] = {"colour histogram": [], "colour histogram + weight": []}
    said: dict[str, list] = {k: [] for k in rows}
    for label, _ in learned + with_colour:
        for k in (label, label + " + weight"):
            rows[k], said[k] = [], []
    unseen = 0
    truth, known = [], []
    for s in iter_samples(data, split):
        truth.append(s.item)
        known.append(s.known)
        measured = s.weight + rng.normal(0.0, weight_sigma_g / 1000.0)
        dist = colour_distances(index, s)
        if not dist:
            unseen += 1
        visual = identify(dist, None, None) if dist else None
        fused = identify(dist, measured, masses)
        _put(rows, said, "colour histogram", visual.name if visual else None, known_flag)
        _put(rows, said, "colour histogram + weight", fused.name, known_flag)
        crops: dict[int, list] = {}
        for label, rec, colour in [(lb, r, None) for lb, r in learned] + [(lb, r, dist) for lb, r in with_colour]:
            if rec.image_size not in crops:
                crops[rec.image_size] = held_crops(s.views, s.tcp, rec.image_size)
            ans = rec.answer(crops[rec.image_size], colour)
            _put(rows, said, label, ans.name, known_flag, ans.known)
            fused = identify(ans.distances, measured, masses, visual_temperature=rec.temperature)
            _put(rows, said, label + " + weight", fused.name, known_flag,
                 ans.known if rec.two_stage else None)
    table = {"split": split, "samples": len(truth), "candidates": len(candidates),
             "samples_without_a_view": unseen, "weight_sigma_g": weight_sigma_g,
             "models": [str(m) for m in models], "rows": {}}
    known_a = np.array(known, bool)
    for method, answers in rows.items():
        right = np.array([a == t for a, t in zip(answers, truth)], bool)
        said_known = np.array(said[method], bool)
        table["rows"][method] = {
            "known_vs_novel": _pct(said_known == known_a),
            "known": _pct(right[known_a]),
            "novel": _pct(right[~known_a]),
            "mixed": _pct(right),
            "counts": {"known": [int(right[known_a].sum()), int(known_a.sum())],
                       "novel": [int(right[~known_a].sum()), int((~known_a).sum())]},
        }
    return table


def _only_net(record: dict, key: str | None) -> dict:
    """The record with one of its nets (key "n" or "k") as its only one; None: as it is."""
    if key is None or key not in record["nets"]:
        return record
    return {**record, "nets": {"n": record["nets"][key]}, "recollection": None}


def _put(rows: dict, said: dict, method: str, answer: str | None, known_flag: dict, called_known: bool | None = None):
    rows[method].append(answer)
    if called_known is None:  # no recollection stage: the answer's own flag
        called_known = known_flag.get(answer, False) if answer is not None else False
    said[method].append(bool(called_known))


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
