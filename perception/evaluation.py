"""The geometric baselines against a labelled data set: the paper's Table 2 counts.

Per view sample, the suction baseline (`suction_affordance` with the sample's
background) is scored two ways: its dense map (`suction_map_counts`) and its ranked
proposals (`suction_proposals` with the stow tree's settings, `suction_proposal_counts`).
Per scene, the grasp baseline (`grasp_affordance` on the saved heightmap) is scored
as a dense map (every valid grasp ranked, `grasp_proposals(..., min_distance_px=0)`)
and as spaced proposals. Counts are pooled over the split (perception.metrics.pool)
before any precision is taken, as the original evaluate.m does.

A trained suction FCN (`suction_model`, `pickfirst train affordances`) adds a row in the
same run, on the same views: its dense map scored as the baseline's is. A trained grasp
FCN (`grasp_model`) adds one too: every grasp the geometry can make on the saved
heightmap, ranked by the network (`perception.affordance_model.GraspNet.rescore`). The
physical column (each method's picks tried in the cell) is `executive.physical_trials`.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from perception.dataset import check_split, read_grasp_labels, read_heightmap, read_scene, read_view_sample
from perception.errors import PerceptionInputError
from perception.grasp import GraspMap, grasp_affordance, grasp_proposals
from perception.metrics import (LABEL_BAD, LABEL_GOOD, SELECTIONS, Counts, GraspLabel, grasp_proposal_counts, pool,
                                suction_map_counts, suction_proposal_counts)
from perception.suction import suction_affordance, suction_proposals
from perception.types import Bounds, Heightmap

DENSE, RANKED = "dense map", "proposals"
KINDS = (DENSE, RANKED)
#: Row names of the table, per kind of selection.
METHODS = {DENSE: "geometric baseline, dense map", RANKED: "geometric baseline, proposals"}
#: Suction proposals as the stow tree asks for them (trees.context.PerceptionSettings defaults).
SUCTION_PROPOSALS = {"max_proposals": 100, "min_distance_px": 12, "peaks_only": False}
#: Grasp proposals: up to 100, centres 10 cells (2 cm) apart.
GRASP_PROPOSALS = {"max_proposals": 100, "min_distance_px": 10}
#: Rank every valid grasp of the dense map.
ALL_GRASPS = {"max_proposals": 10**9, "min_distance_px": 0}


@dataclass
class AffordanceEvaluation:
    """Pooled counts of one split, with what the labels hold."""

    split: str
    scenes: int = 0
    views: int = 0
    suction: dict[str, dict[str, Counts]] = field(default_factory=lambda: {k: pool([]) for k in KINDS})
    grasp: dict[str, dict[str, Counts]] = field(default_factory=lambda: {k: pool([]) for k in KINDS})
    suction_trials: int = 0  # attempts behind the suction labels (scene files)
    suction_pixels: dict[str, int] = field(default_factory=lambda: {"good": 0, "bad": 0})  # labelled pixels
    grasp_labels: dict[str, int] = field(default_factory=lambda: {"good": 0, "bad": 0})  # one per attempt
    seconds: float = 0.0
    networks: dict[str, dict[str, Counts]] = field(default_factory=dict)  # row -> suction counts of a trained FCN
    grasp_networks: dict[str, dict[str, Counts]] = field(default_factory=dict)  # row -> grasp counts of a trained FCN

    def results(self) -> dict[str, dict[str, dict[str, Counts]]]:
        """{method: {"suction": counts, "grasp": counts}}, as perception.metrics.table_markdown takes."""
        out = {METHODS[k]: {"suction": self.suction[k], "grasp": self.grasp[k]} for k in KINDS}
        out.update({row: {"suction": counts} for row, counts in self.networks.items()})
        out.update({row: {"grasp": counts} for row, counts in self.grasp_networks.items()})
        return out

    def as_dict(self) -> dict:
        def counts(c: Mapping[str, Counts]) -> dict:
            return {s: {"tp": c[s].tp, "fp": c[s].fp, "precision": c[s].precision} for s in SELECTIONS}
        return {
            "split": self.split, "scenes": self.scenes, "views": self.views,
            "suction_trials": self.suction_trials, "suction_labelled_pixels": dict(self.suction_pixels),
            "grasp_trials": sum(self.grasp_labels.values()), "grasp_labels": dict(self.grasp_labels),
            "counts": {**{METHODS[k]: {"suction": counts(self.suction[k]), "grasp": counts(self.grasp[k])}
                          for k in KINDS},
                       **{row: {"suction": counts(c)} for row, c in self.networks.items()},
                       **{row: {"grasp": counts(c)} for row, c in self.grasp_networks.items()}},
        }


def suction_counts(view, background, label: np.ndarray, bounds: Bounds | None = None) -> dict[str, dict[str, Counts]]:
    """{DENSE: counts, RANKED: counts} of the suction baseline on one labelled view."""
    smap = suction_affordance(view, background)
    ranked = suction_proposals(smap, bounds=bounds, **SUCTION_PROPOSALS)
    return {DENSE: suction_map_counts(smap.affordance, label), RANKED: suction_proposal_counts(ranked, label)}


def grasp_counts(heightmap: Heightmap, labels: list[GraspLabel], gmap: GraspMap | None = None
                 ) -> dict[str, dict[str, Counts]]:
    """{DENSE: counts, RANKED: counts} of the grasp baseline on one labelled heightmap
    (`gmap`: its `grasp_affordance`, when the caller has it already)."""
    gmap = grasp_affordance(heightmap) if gmap is None else gmap
    return {DENSE: grasp_proposal_counts(grasp_proposals(gmap, **ALL_GRASPS), labels),
            RANKED: grasp_proposal_counts(grasp_proposals(gmap, **GRASP_PROPOSALS), labels)}


def _add(total: dict[str, dict[str, Counts]], sample: dict[str, dict[str, Counts]]) -> None:
    for k in KINDS:
        total[k] = pool([total[k], sample[k]])


def evaluate_split(root: str | Path, split: str = "test", progress: Callable[[str], None] | None = None,
                   suction_model: str | Path | None = None, device: str = "cpu",
                   suction_labels: str = "trials", grasp_model: str | Path | None = None) -> AffordanceEvaluation:
    """Score both baselines (and trained suction and grasp FCNs, if given) on every scene of
    `root/split` (checked complete first). `suction_labels`: "trials" (`label/`, the
    physical attempts) or "seal" (`label-seal/`, the seal model every few pixels)."""
    if suction_labels not in ("trials", "seal"):
        raise ValueError(f"suction labels must be 'trials' or 'seal', got {suction_labels!r}")
    t0 = time.perf_counter()
    folder, scenes = check_split(root, split)
    ev = AffordanceEvaluation(split)
    fcn = _suction_net(suction_model, device) if suction_model is not None else None
    row = f"suction FCN ({Path(suction_model).name}), dense map" if suction_model is not None else ""
    gnet = _grasp_net(grasp_model, device) if grasp_model is not None else None
    grow = f"grasp FCN ({Path(grasp_model).name}), feasible grasps ranked" if grasp_model is not None else ""
    for n, scene in enumerate(scenes, 1):
        info = read_scene(folder, scene)
        for name in info.samples:
            s = read_view_sample(folder, name)
            if suction_labels == "seal":
                s.label = _seal_label(folder, name, s.label.shape)
            _add(ev.suction, suction_counts(s.view, s.background, s.label, info.bounds))
            if fcn is not None:
                mine = suction_map_counts(fcn.affordances([s.view])[0], s.label)
                ev.networks[row] = pool([ev.networks[row], mine]) if row in ev.networks else mine
            ev.suction_pixels["good"] += int(np.count_nonzero(s.label == LABEL_GOOD))
            ev.suction_pixels["bad"] += int(np.count_nonzero(s.label == LABEL_BAD))
            ev.views += 1
        ev.suction_trials += info.suction_trials
        labels = read_grasp_labels(folder, scene)
        heightmap = read_heightmap(folder, info)
        gmap = grasp_affordance(heightmap)  # the baseline's, and the feasible grasps the FCN re-scores
        _add(ev.grasp, grasp_counts(heightmap, labels, gmap))
        if gnet is not None:
            mine = grasp_proposal_counts(grasp_proposals(gnet.rescore(gmap), **ALL_GRASPS), labels)
            ev.grasp_networks[grow] = pool([ev.grasp_networks[grow], mine]) if grow in ev.grasp_networks else mine
        ev.grasp_labels["good"] += sum(lab.good for lab in labels)
        ev.grasp_labels["bad"] += sum(not lab.good for lab in labels)
        ev.scenes += 1
        if progress is not None:
            progress(f"eval {split}/{scene}: {len(info.samples)} views, {len(labels)} grasp labels [{n}/{len(scenes)}]")
    ev.seconds = time.perf_counter() - t0
    return ev


def _seal_label(folder: Path, sample: str, shape: tuple[int, ...]) -> np.ndarray:
    from perception.dataset import _read_label

    path = folder / "label-seal" / f"{sample}.png"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no seal label (make the data set with --seal-stride > 0)")
    label = _read_label(path)
    if label.shape != shape:
        raise PerceptionInputError(f"{path}: expected {shape}, got {label.shape}")
    return label


def _suction_net(path: str | Path, device: str):
    from perception.affordance_model import SuctionNet  # torch only when a network is scored

    return SuctionNet.load(path, device)


def _grasp_net(path: str | Path, device: str):
    from perception.affordance_model import GraspNet  # torch only when a network is scored

    return GraspNet.load(path, device)


def counts_markdown(ev: AffordanceEvaluation) -> str:
    """How many selected predictions were labelled (TP + FP) behind each precision of the table."""
    head = ["Method"] + [f"{'Suction' if t == 'suction' else 'Grasping'} {s}" for t in ("suction", "grasp")
                         for s in SELECTIONS]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
    for k in KINDS:
        cells = [METHODS[k]] + [f"{c[s].tp}/{c[s].tp + c[s].fp}" for c in (ev.suction[k], ev.grasp[k])
                                for s in SELECTIONS]
        lines.append("| " + " | ".join(cells) + " |")
    for row, c in ev.networks.items():
        cells = [row] + [f"{c[s].tp}/{c[s].tp + c[s].fp}" for s in SELECTIONS] + ["-"] * len(SELECTIONS)
        lines.append("| " + " | ".join(cells) + " |")
    for row, c in ev.grasp_networks.items():
        cells = [row] + ["-"] * len(SELECTIONS) + [f"{c[s].tp}/{c[s].tp + c[s].fp}" for s in SELECTIONS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
