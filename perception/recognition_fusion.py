"""Fusing a matching network's distances with the colour matcher's, and calibrating both.

The colour descriptor (`perception.recognition`) and the learned embeddings fail on
different objects (on the benchmark's test split, each is right on a quarter to a third
of the samples the other gets wrong), so a trained model may carry a *colour
temperature*: its answer then adds the colour distance divided by that temperature to
the network's calibrated distance, a sum of two log-likelihoods. Both temperatures are
chosen on validation data only (`calibrate`: the one that maximises the validation
log-likelihood of the true item), the network's first, then the colour's with the
network's fixed; "no colour" is a candidate too, so a model whose validation data say
the colour adds nothing carries none.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

#: Candidate temperatures (distance units per factor e of likelihood).
TEMPERATURES = np.geomspace(0.01, 10.0, 61)


def log_likelihood(logits: np.ndarray, truth: np.ndarray) -> float:
    """Mean log softmax probability of the true column of each row."""
    z = logits - logits.max(axis=1, keepdims=True)
    return float((z[np.arange(len(z)), truth] - np.log(np.exp(z).sum(axis=1))).mean())


def calibrate(d: np.ndarray, truth: np.ndarray, prior: np.ndarray | None = None,
              allow_none: bool = False) -> float | None:
    """The temperature of `d` (samples x items distances) that maximises the validation
    log-likelihood of `truth` (one column per row), with `prior` (calibrated distances
    of another cue, fixed) added; the first of equal candidates wins. `allow_none`: None
    (leave `d` out) is a candidate too, tried first."""
    base = np.zeros_like(d) if prior is None else prior
    d = _finite(d)
    best = None if allow_none else 1.0
    best_ll = log_likelihood(-base, truth) if allow_none else -np.inf
    for t in TEMPERATURES:
        ll = log_likelihood(-(base + d / t), truth)
        if ll > best_ll + 1e-12:  # float noise is no improvement
            best, best_ll = float(t), ll
    return best


def fuse(net_d: np.ndarray, colour_d: np.ndarray, colour_temperature: float | None) -> np.ndarray:
    """Calibrated network distances plus the colour's (`colour_d` in the descriptor's
    units; an item the colour matcher could not index counts as the worst of them)."""
    if colour_temperature is None:
        return net_d
    return net_d + _finite(colour_d) / colour_temperature


def _finite(d: np.ndarray) -> np.ndarray:
    """`d` with missing (inf) entries set to the row's worst finite distance (1 if none)."""
    d = np.array(d, float)
    bad = ~np.isfinite(d)
    if bad.any():
        worst = np.where(np.isfinite(d), d, -np.inf).max(axis=-1, keepdims=True)
        worst = np.where(np.isfinite(worst), worst, 1.0)
        d = np.where(bad, np.broadcast_to(worst, d.shape), d)
    return d


def colour_item_distances(data: str | Path, split: str, samples: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """(len(samples), len(names)): the colour matcher's distance from each sample (by its
    position in the split, all its views, the tree's segmentation) to each named catalog
    item (inf where an item has no usable product image)."""
    from perception.recognition import ProductIndex
    from perception.recognition_eval import colour_distances, iter_samples, load_catalog

    catalog = {c.name: c for c in load_catalog(data)}
    index = ProductIndex([(n, catalog[n].images) for n in names], skip_unusable=True)
    order = np.argsort(samples, kind="stable")
    out = np.full((len(samples), len(names)), np.inf)
    for row, sample in zip(order, iter_samples(data, split, only=samples)):
        found = colour_distances(index, sample)
        out[row] = [found.get(n, np.inf) for n in names]
    return out
