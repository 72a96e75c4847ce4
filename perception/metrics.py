"""Precision of affordance predictions against manual labels, as the paper's Table 2.

Zeng et al. report, for suction and for parallel-jaw grasping, the precision of the
top-1, top 1 %, top 5 % and top 10 % predictions against manual annotations. These are
the pure functions an evaluation command calls per sample; counts are pooled over a
data set before taking the precision (as the original `evaluate.m` sums TP and FP
over all test samples).

Labels:

* suction: a label image of the view's size, PNG convention 0 = bad, 128 = good,
  255 = unlabelled (the original `label/*.png`);
* grasps: a list of `GraspLabel(pixel=(col, row), angle, good)` in heightmap pixels,
  the angle being the jaw-closing direction (radians, mod 180 degrees).

Selections:

* dense map: top-1 = pixels within 1e-4 of the map's maximum (the original's
  `max - 0.0001`); top f = pixels whose value is at least the n-th largest value,
  n = ceil(f x number of pixels) (ties at the threshold are all taken). Pixels with
  value 0 are never selected (no prediction there);
* ranked proposals (best first): top-1 = the first; top f = the first
  max(1, ceil(f x number of proposals)).

A selected suction pixel counts as a true positive when labelled good, a false positive
when labelled bad, and not at all when unlabelled. A grasp proposal is decided by the
nearest label (pixel distance) within 4 px and 11.25 degrees (the tolerance of the
paper's grasp evaluation: half a rotation step): good -> true positive, bad -> false
positive (a tie in distance counts as bad), no label in tolerance -> not counted.
Precision = TP / (TP + FP), None when nothing selected was labelled.
"""
from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from perception.errors import PerceptionInputError

#: Selections, in the order of the paper's table.
SELECTIONS = ("top-1", "top 1%", "top 5%", "top 10%")
FRACTIONS = {"top 1%": 0.01, "top 5%": 0.05, "top 10%": 0.10}
#: Label image values (PNG convention of the ARC data set).
LABEL_BAD, LABEL_GOOD, LABEL_UNLABELLED = 0, 128, 255
#: Grasp matching tolerance: pixels and radians (half of 22.5 degrees).
GRASP_PIXEL_TOLERANCE = 4.0
GRASP_ANGLE_TOLERANCE = math.radians(11.25)
#: The original top-1 selection: everything within this of the maximum.
TOP1_EPS = 1e-4
#: Table columns.
TASKS = ("suction", "grasp")


@dataclass(frozen=True)
class Counts:
    """True and false positives of one selection; add them to pool samples."""

    tp: int = 0
    fp: int = 0

    def __add__(self, other: "Counts") -> "Counts":
        return Counts(self.tp + other.tp, self.fp + other.fp)

    @property
    def precision(self) -> float | None:
        n = self.tp + self.fp
        return self.tp / n if n else None


@dataclass(frozen=True)
class GraspLabel:
    """A manually labelled grasp: centre (col, row) in heightmap pixels, jaw angle, verdict."""

    pixel: tuple[float, float]
    angle: float  # radians, direction the jaws close in; mod pi
    good: bool


def _check_label(label: object, shape: tuple[int, ...] | None, name: str = "label") -> np.ndarray:
    lab = np.asarray(label)
    if lab.ndim != 2:
        raise PerceptionInputError(f"{name}: expected an (H, W) label image, got shape {lab.shape}")
    if shape is not None and lab.shape != tuple(shape):
        raise PerceptionInputError(f"{name}: expected shape {tuple(shape)} (the affordance map's), got {lab.shape}")
    if not np.issubdtype(lab.dtype, np.integer):
        raise PerceptionInputError(f"{name}: expected integer labels 0 / 128 / 255, got dtype {lab.dtype}")
    bad = ~np.isin(lab, (LABEL_BAD, LABEL_GOOD, LABEL_UNLABELLED))
    if bad.any():
        raise PerceptionInputError(
            f"{name}: expected only 0 (bad), 128 (good) and 255 (unlabelled), found {sorted(np.unique(lab[bad]))[:5]}"
        )
    return lab


def _count_pixels(selected: np.ndarray, label: np.ndarray) -> Counts:
    return Counts(int(np.count_nonzero(selected & (label == LABEL_GOOD))),
                  int(np.count_nonzero(selected & (label == LABEL_BAD))))


def suction_map_counts(affordance: np.ndarray, label: np.ndarray) -> dict[str, Counts]:
    """Counts of the top-1 / 1 % / 5 % / 10 % pixels of a dense affordance map (one view)."""
    aff = np.asarray(affordance)
    if aff.ndim != 2 or not np.issubdtype(aff.dtype, np.floating) or not np.isfinite(aff).all():
        raise PerceptionInputError(f"affordance: expected a finite (H, W) float map, got {aff.shape} {aff.dtype}")
    lab = _check_label(label, aff.shape)
    flat = aff.ravel()
    positive = aff > 0
    out = {"top-1": _count_pixels(positive & (aff >= float(flat.max()) - TOP1_EPS), lab)}
    for name, f in FRACTIONS.items():
        n = max(1, int(math.ceil(f * flat.size)))
        t = np.partition(flat, flat.size - n)[flat.size - n]  # n-th largest
        out[name] = _count_pixels(positive & (aff >= t), lab)
    return out


def _top_counts(ranked_outcomes: Sequence[int]) -> dict[str, Counts]:
    """Counts of the top-1 / top f of a ranked list of outcomes (+1 good, -1 bad, 0 none)."""
    o = np.asarray(ranked_outcomes, dtype=np.int64)

    def counts(n: int) -> Counts:
        head = o[:n]
        return Counts(int(np.count_nonzero(head > 0)), int(np.count_nonzero(head < 0)))

    out = {"top-1": counts(1)}
    for name, f in FRACTIONS.items():
        out[name] = counts(max(1, int(math.ceil(f * o.size))))
    return out


def suction_proposal_counts(proposals: Sequence, label: np.ndarray) -> dict[str, Counts]:
    """Counts of ranked suction proposals (best first): the label at each one's pixel (u, v)."""
    lab = _check_label(label, None)
    h, w = lab.shape
    outcomes = []
    for i, p in enumerate(proposals):
        u, v = (int(round(q)) for q in p.pixel)
        if not (0 <= u < w and 0 <= v < h):
            raise PerceptionInputError(f"proposals[{i}].pixel: {p.pixel} is outside the {w} x {h} label image")
        value = lab[v, u]
        outcomes.append(1 if value == LABEL_GOOD else (-1 if value == LABEL_BAD else 0))
    return _top_counts(outcomes)


def _angle_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unsigned difference of jaw angles modulo pi (a jaw at a and a + pi is the same)."""
    d = np.mod(np.asarray(a, np.float64) - np.asarray(b, np.float64), math.pi)
    return np.minimum(d, math.pi - d)


def grasp_outcomes(proposals: Sequence, labels: Sequence, pixel_tolerance: float = GRASP_PIXEL_TOLERANCE,
                   angle_tolerance: float = GRASP_ANGLE_TOLERANCE) -> np.ndarray:
    """Per proposal: +1 (nearest label in tolerance is good), -1 (bad), 0 (none in tolerance)."""
    if not (np.isfinite(pixel_tolerance) and pixel_tolerance >= 0):
        raise PerceptionInputError(f"pixel_tolerance: expected a non-negative number of pixels, got {pixel_tolerance}")
    if not (np.isfinite(angle_tolerance) and angle_tolerance >= 0):
        raise PerceptionInputError(f"angle_tolerance: expected a non-negative angle in radians, got {angle_tolerance}")
    if len(proposals) == 0:
        return np.zeros(0, np.int64)
    labs = [lab if isinstance(lab, GraspLabel) else GraspLabel(*lab) for lab in labels]
    if not labs:
        return np.zeros(len(proposals), np.int64)
    lp = np.array([lab.pixel for lab in labs], np.float64).reshape(-1, 2)
    la = np.array([lab.angle for lab in labs], np.float64)
    lg = np.array([bool(lab.good) for lab in labs])
    if not (np.isfinite(lp).all() and np.isfinite(la).all()):
        raise PerceptionInputError("labels: expected finite pixels and angles")
    pp = np.array([p.pixel for p in proposals], np.float64).reshape(-1, 2)
    pa = np.array([p.angle for p in proposals], np.float64)
    dist = np.hypot(pp[:, None, 0] - lp[None, :, 0], pp[:, None, 1] - lp[None, :, 1])
    match = (dist <= pixel_tolerance + 1e-9) & (_angle_diff(pa[:, None], la[None, :]) <= angle_tolerance + 1e-9)
    dist = np.where(match, dist, np.inf)
    out = np.zeros(len(proposals), np.int64)
    any_match = match.any(axis=1)
    best = dist.min(axis=1)
    nearest = match & (dist <= best[:, None])  # all labels at the nearest distance
    good_only = (nearest & lg[None, :]).any(axis=1) & ~(nearest & ~lg[None, :]).any(axis=1)
    out[any_match] = np.where(good_only[any_match], 1, -1)
    return out


def grasp_proposal_counts(proposals: Sequence, labels: Sequence, pixel_tolerance: float = GRASP_PIXEL_TOLERANCE,
                          angle_tolerance: float = GRASP_ANGLE_TOLERANCE) -> dict[str, Counts]:
    """Counts of ranked grasp proposals (best first) against labelled grasps (see module doc)."""
    return _top_counts(grasp_outcomes(proposals, labels, pixel_tolerance, angle_tolerance))


def pool(samples: Iterable[Mapping[str, Counts]]) -> dict[str, Counts]:
    """Sum per-sample counts selection by selection (the data-set precision pools TP, FP)."""
    total = {name: Counts() for name in SELECTIONS}
    for sample in samples:
        for name in SELECTIONS:
            total[name] = total[name] + sample.get(name, Counts())
    return total


def precisions(counts: Mapping[str, Counts]) -> dict[str, float | None]:
    """{selection: precision or None} in table order."""
    return {name: counts[name].precision if name in counts else None for name in SELECTIONS}


def _as_precision(value) -> float | None:
    if value is None:
        return None
    if isinstance(value, Counts):
        return value.precision
    v = float(value)
    if not (0.0 <= v <= 1.0):
        raise PerceptionInputError(f"results: expected precisions in [0, 1], got {v}")
    return v


def _normalise(results: Mapping[str, Mapping[str, Mapping[str, object]]]) -> dict:
    if not isinstance(results, Mapping):
        raise PerceptionInputError("results: expected {method: {'suction' | 'grasp': {selection: precision}}}")
    out = {}
    for method, tasks in results.items():
        if not isinstance(tasks, Mapping) or not set(tasks) <= set(TASKS):
            raise PerceptionInputError(
                f"results[{method!r}]: expected a mapping with keys among {TASKS}, got {tasks!r}"
            )
        out[str(method)] = {
            task: {name: _as_precision(tasks[task].get(name)) for name in SELECTIONS} for task in TASKS if task in tasks
        }
    return out


def table_markdown(results: Mapping[str, Mapping[str, Mapping[str, object]]]) -> str:
    """The paper's Table 2 layout as Markdown: one row per method, suction then grasping
    precision (percent, one decimal) at top-1, top 1 %, top 5 %, top 10 %; "-" where a
    value is missing or nothing selected was labelled.

    `results` = {method: {"suction": {selection: precision | Counts}, "grasp": {...}}}.
    """
    norm = _normalise(results)
    head = ["Method"] + [f"{'Suction' if t == 'suction' else 'Grasping'} {s}" for t in TASKS for s in SELECTIONS]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
    for method, tasks in norm.items():
        cells = [method]
        for t in TASKS:
            for s in SELECTIONS:
                v = tasks.get(t, {}).get(s)
                cells.append("-" if v is None else f"{100.0 * v:.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def table_json(results: Mapping[str, Mapping[str, Mapping[str, object]]]) -> str:
    """The same table as JSON: {method: {task: {selection: precision (0..1) or null}}}."""
    return json.dumps(_normalise(results), indent=2, sort_keys=False)
