"""A recognition data set as the matching networks train on it: square crops, a validation split.

`crop_set` cuts every view of a split (`perception.object_crops`) and every product
image of the items the split's samples name, once; the result is cached in
`DIR/.crops/` under a hash of the split's `samples.json` and the catalog, so the
rows of Table 3 that train one after another cut the images once.

`validation_split` keeps what the networks never train on but the threshold of the
recollection stage and the distance temperature are chosen on (the paper chose its
threshold on the test set; here no test item is used): one sample of every training
identity (known, seen in another pose) and every sample of a tenth of the pool
identities (novel stand-ins: never seen, products included).
"""
from __future__ import annotations

import hashlib
import io
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.object_crops import held_crops, product_crop
from perception.recognition_eval import iter_samples, load_catalog

log = logging.getLogger(__name__)
CACHE_VERSION = 1
#: Every VALIDATION_POOL_EVERY-th pool identity (by name) is a novel stand-in for validation.
VALIDATION_POOL_EVERY = 10


@dataclass
class CropSet:
    """Crops of one split. Identities are indices into `names`."""

    names: list[str]
    sources: list[str]  # "arc" or "pool"
    masses: list[float]
    products: list[np.ndarray]  # per identity: (K, S, S, 3) uint8
    views: np.ndarray  # (N, S, S, 3) uint8, every usable view
    view_item: np.ndarray  # (N,) identity of each view
    view_sample: np.ndarray  # (N,) sample number of each view (views of one sample are fused)
    sample_item: np.ndarray  # (M,) identity of each sample
    sample_weight: np.ndarray  # (M,) true weight, kg

    @property
    def size(self) -> int:
        return int(self.views.shape[1]) if len(self.views) else int(self.products[0].shape[1])


@dataclass(frozen=True)
class Validation:
    """Index arrays into a CropSet."""

    train_ids: np.ndarray  # identities trained on (their products and their other samples)
    novel_ids: np.ndarray  # identities kept out entirely
    known_samples: np.ndarray  # held-out samples of training identities
    novel_samples: np.ndarray  # samples of the novel identities
    train_views: np.ndarray  # views the networks train on


def _cache_key(data: Path, split: str, size: int) -> str:
    h = hashlib.sha1(f"{CACHE_VERSION}:{size}:{split}".encode())
    for f in (data / split / "samples.json", data / "products" / "catalog.json"):
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def crop_set(data: str | Path, split: str, size: int, cache: bool = True, progress=None) -> CropSet:
    """Every view and product of `split`, cut to `size` x `size` crops."""
    data = Path(data)
    path = data / ".crops" / f"{split}-{size}-{_cache_key(data, split, size)}.npz"
    if cache and path.exists():
        return _load(path)
    catalog = {c.name: c for c in load_catalog(data)}
    names: list[str] = []
    index: dict[str, int] = {}
    views, view_item, view_sample, sample_item, sample_weight = [], [], [], [], []
    for k, sample in enumerate(iter_samples(data, split)):
        if sample.item not in index:
            index[sample.item] = len(names)
            names.append(sample.item)
        crops = held_crops(sample.views, sample.tcp, size)
        views += crops
        view_item += [index[sample.item]] * len(crops)
        view_sample += [k] * len(crops)
        sample_item.append(index[sample.item])
        sample_weight.append(sample.weight)
        if progress and (k + 1) % 100 == 0:
            progress(f"crops {split}: {k + 1} samples")
    products = []
    for name in names:
        crops = [c for c in (product_crop(img, size) for img in catalog[name].images) if c is not None]
        if not crops:
            raise ValueError(f"{data / 'products' / name}: no product found in any of its images")
        products.append(np.stack(crops))
    out = CropSet(names, [catalog[n].source for n in names], [catalog[n].weight for n in names], products,
                  np.stack(views) if views else np.zeros((0, size, size, 3), np.uint8),
                  np.asarray(view_item, np.int64), np.asarray(view_sample, np.int64),
                  np.asarray(sample_item, np.int64), np.asarray(sample_weight, np.float64))
    if cache:
        _save(path, out)
    return out


def validation_split(crops: CropSet) -> Validation:
    pool = sorted((n, i) for i, (n, s) in enumerate(zip(crops.names, crops.sources)) if s == "pool")
    novel = np.asarray(sorted(i for k, (_, i) in enumerate(pool) if k % VALIDATION_POOL_EVERY == VALIDATION_POOL_EVERY - 1),
                       np.int64)
    is_novel = np.isin(np.arange(len(crops.names)), novel)
    train_ids = np.flatnonzero(~is_novel)
    known_samples = []
    for i in train_ids:  # the last sample of each training identity that has more than one
        own = np.flatnonzero(crops.sample_item == i)
        if len(own) > 1:
            known_samples.append(own[-1])
    known_samples = np.asarray(known_samples, np.int64)
    novel_samples = np.flatnonzero(is_novel[crops.sample_item])
    held = np.isin(crops.view_sample, np.concatenate([known_samples, novel_samples]))
    return Validation(train_ids, novel, known_samples, novel_samples, np.flatnonzero(~held))


def _save(path: Path, c: CropSet) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    counts = np.asarray([len(p) for p in c.products], np.int64)
    buf = io.BytesIO()
    np.savez(buf, names=np.asarray(c.names), sources=np.asarray(c.sources), masses=np.asarray(c.masses),
             products=np.concatenate(c.products), product_counts=counts, views=c.views, view_item=c.view_item,
             view_sample=c.view_sample, sample_item=c.sample_item, sample_weight=c.sample_weight)
    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(buf.getvalue())
    tmp.replace(path)  # a crash mid-write never leaves a half cache


def _load(path: Path) -> CropSet:
    with np.load(path) as npz:
        z = {k: npz[k] for k in npz.files}  # each npz[k] reads the array anew: once each
    bounds = np.concatenate([[0], np.cumsum(z["product_counts"])])
    products = [z["products"][a:b] for a, b in zip(bounds[:-1], bounds[1:])]
    return CropSet([str(n) for n in z["names"]], [str(s) for s in z["sources"]], [float(m) for m in z["masses"]],
                   products, z["views"], z["view_item"], z["view_sample"], z["sample_item"], z["sample_weight"])
