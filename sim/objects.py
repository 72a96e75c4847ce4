"""The object set: which pybullet_data models, with what mass, colour and material.

Each object has a name a person can read ("blob-017-red"), a mass in kilograms, a
`porous` flag (suction cannot seal on it) and a `known` flag (the paper's split:
known objects were in training, novel ones were not). A set is drawn from a seed, so
the same seed gives the same scene.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import pybullet_data

from sim.suction_model import SealTag

# Well-separated hues, so that a person (and a colour-based baseline) tells them apart.
PALETTE: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("red", (0.85, 0.12, 0.10)),
    ("orange", (0.95, 0.55, 0.05)),
    ("yellow", (0.92, 0.85, 0.10)),
    ("lime", (0.55, 0.85, 0.15)),
    ("green", (0.10, 0.60, 0.20)),
    ("teal", (0.05, 0.65, 0.60)),
    ("cyan", (0.20, 0.80, 0.95)),
    ("blue", (0.10, 0.25, 0.85)),
    ("violet", (0.50, 0.20, 0.80)),
    ("magenta", (0.85, 0.15, 0.65)),
    ("pink", (0.98, 0.60, 0.70)),
    ("brown", (0.50, 0.30, 0.12)),
    ("white", (0.92, 0.92, 0.90)),
    ("black", (0.12, 0.12, 0.12)),
    ("olive", (0.50, 0.50, 0.10)),
    ("navy", (0.10, 0.10, 0.40)),
    ("salmon", (0.95, 0.50, 0.40)),
    ("mint", (0.60, 0.95, 0.75)),
    ("gold", (0.80, 0.65, 0.20)),
    ("maroon", (0.45, 0.05, 0.10)),
)

RANDOM_URDF_COUNT = 1000
#: random_urdfs meshes no cell could pick or a catalog photograph: 168 has no usable vertices
#: (NaN), 295, 297, 602 and 824 are paper-thin chips under 2 cm (at scale 1: smallest side
#: under 4 mm, largest under 3 cm). `mesh_extent` measures them; a test checks this list.
URDF_MESH_SCALE = 0.015  # the meshScale every random_urdfs URDF gives its mesh
UNUSABLE_URDFS = frozenset({168, 295, 297, 602, 824})


@dataclass(frozen=True)
class ObjectSpec:
    name: str
    urdf: str  # absolute path
    mass: float  # kilograms
    color: tuple[float, float, float]
    porous: bool = False
    known: bool = True
    scale: float = 1.0
    texture: str | None = None  # an image the visual mesh maps (ARC items); None: flat `color`
    friction: float = 0.8
    photo: str | None = None  # a real product photo (ARC items' top.jpg)
    item_type: str = "blob"  # ARC item type (box, book, ...), "blob" for random_urdfs shapes
    transparent: bool = False  # depth cameras see (almost) nothing of it
    seal_tag: SealTag | None = None  # porous: where a cup can still seal (the marbles' card)


def data_path(*parts: str) -> str:
    return os.path.join(pybullet_data.getDataPath(), *parts)


def random_urdf(index: int) -> str:
    return data_path("random_urdfs", f"{index:03d}", f"{index:03d}.urdf")


def default_object_set(seed: int, count: int = 10, porous_fraction: float = 0.1,
                       mass_range: tuple[float, float] = (0.05, 0.45)) -> list[ObjectSpec]:
    """`count` objects from pybullet_data (random_urdfs blobs and the mug), half known.

    Masses are spread over `mass_range` at least 20 g apart, as a product catalog's
    weights usually are; colours come from the palette without repeats up to its size.
    """
    if count < 0:
        raise ValueError(f"object count must be >= 0, got {count}")
    rng = np.random.default_rng(seed)
    indices = rng.choice(RANDOM_URDF_COUNT, size=count, replace=False)
    colors = rng.permutation(len(PALETTE))
    indices = _replace_unusable(indices, seed)
    lo, hi = mass_range
    slots = np.linspace(lo, hi, max(count, 1))
    masses = rng.permutation(slots)[:count] if count else []
    porous_count = int(round(porous_fraction * count))
    porous = set(rng.choice(count, size=porous_count, replace=False).tolist()) if count else set()
    known = set(rng.choice(count, size=count // 2, replace=False).tolist()) if count else set()
    specs = []
    for i in range(count):
        cname, rgb = _palette_colour(colors, i)
        use_mug = i == 0 and count > 3
        urdf = data_path("objects", "mug.urdf") if use_mug else random_urdf(int(indices[i]))
        base = "mug" if use_mug else f"blob{int(indices[i]):03d}"
        specs.append(ObjectSpec(
            name=f"{base}-{cname}", urdf=urdf, mass=round(float(masses[i]), 3), color=rgb,
            porous=i in porous, known=i in known,
        ))
    return specs


def _palette_colour(colors: np.ndarray, i: int) -> tuple[str, tuple[float, float, float]]:
    """The i-th object's colour name and RGB from a permutation of the palette; past the
    palette's size the names repeat with a number ("red2")."""
    cname, rgb = PALETTE[int(colors[i % len(PALETTE)])]
    if i >= len(PALETTE):
        cname = f"{cname}{i // len(PALETTE) + 1}"
    return cname, rgb


def _replace_unusable(indices: np.ndarray, seed: int) -> np.ndarray:
    """Swap unusable meshes for others, drawn from a generator of their own, so that every
    other draw of the scene (colours, masses, materials) stays what the seed always gave."""
    bad = [i for i, idx in enumerate(indices) if int(idx) in UNUSABLE_URDFS]
    if not bad:
        return indices
    out = indices.copy()
    spare = np.random.default_rng([seed, 1]).permutation(RANDOM_URDF_COUNT)
    taken = set(int(v) for v in indices)
    fresh = (int(v) for v in spare if int(v) not in taken and int(v) not in UNUSABLE_URDFS)
    for i in bad:
        out[i] = next(fresh)
    return out


def mesh_extent(index: int) -> np.ndarray:
    """Sorted side lengths (metres, at scale 1) of a random_urdfs mesh's bounding box; NaN
    where the mesh has no finite vertex."""
    path = data_path("random_urdfs", f"{index:03d}", f"{index:03d}.obj")
    with open(path) as f:
        verts = np.array([[float(v) for v in line.split()[1:4]] for line in f if line.startswith("v ")])
    finite = verts[np.isfinite(verts).all(axis=1)] if verts.size else verts
    if finite.size == 0:
        return np.full(3, np.nan)
    return np.sort((finite.max(axis=0) - finite.min(axis=0)) * URDF_MESH_SCALE)


# -- known / novel pools (the data sets' held-out split) -------------------------------
POOLS = ("known", "novel")


def pool_indices(pool: str) -> list[int]:
    """random_urdfs indices of a pool: "known" = even, "novel" = odd.

    The paper evaluates on novel objects, never seen in training. The blobs are random
    shapes, so index parity is as good a split as any, and it needs no seed: it cannot
    change with a numpy version or a generator's settings.
    """
    if pool not in POOLS:
        raise ValueError(f"object pool must be one of {POOLS}, got {pool!r}")
    return list(range(0 if pool == "known" else 1, RANDOM_URDF_COUNT, 2))


def pool_object_set(seed: int, count: int, pool: str, porous_fraction: float = 0.1,
                    mass_range: tuple[float, float] = (0.05, 0.45),
                    scale_range: tuple[float, float] = (0.6, 1.0)) -> list[ObjectSpec]:
    """`count` random_urdfs blobs drawn from one pool (`pool_indices`), for the data sets.

    Like `default_object_set` (distinct palette colours, masses spread over
    `mass_range`, a `porous_fraction` of porous objects), but every object comes from
    `pool` and is marked `known` accordingly, and each is scaled by a factor drawn from
    `scale_range`: at scale 1 the blobs are 10-16 cm across, most of them wider than
    the 11 cm jaw opening; the ARC items were mostly 5-15 cm.
    """
    indices = pool_indices(pool)
    if not 0 <= count <= len(indices):
        raise ValueError(f"object count must be in [0, {len(indices)}], got {count}")
    lo_s, hi_s = scale_range
    if not 0 < lo_s <= hi_s:
        raise ValueError(f"scale_range must be 0 < low <= high, got {scale_range}")
    rng = np.random.default_rng(seed)
    chosen = rng.choice(indices, size=count, replace=False)
    colors = rng.permutation(len(PALETTE))
    slots = np.linspace(mass_range[0], mass_range[1], max(count, 1))
    masses = rng.permutation(slots)[:count]
    porous = set(rng.choice(count, size=int(round(porous_fraction * count)), replace=False).tolist()) if count else set()
    scales = rng.uniform(lo_s, hi_s, size=count)
    specs = []
    for i in range(count):
        cname, rgb = _palette_colour(colors, i)
        index = int(chosen[i])
        specs.append(ObjectSpec(
            name=f"blob{index:03d}-{cname}", urdf=random_urdf(index), mass=round(float(masses[i]), 3), color=rgb,
            porous=i in porous, known=pool == "known", scale=round(float(scales[i]), 3),
        ))
    return specs
