"""A pool of generated products: hundreds of identities for a learned recognizer to train on.

Each pool product is a box, a cylinder or a bag (a flat, soft-looking box) with a
generated label: a background colour, stripes or colour blocks, a round or square
"logo", and a few words of text. Index `i` of the pool always gives the same product
(its own generator, seeded by `[POOL_SEED, i]`), so a data set names pool products by
index. Pool products are never ARC items: training on them leaks nothing of the novel
ARC items. Assets are cached like the ARC items' (`sim.item_assets.cache_root()/pool`).
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from sim.item_assets import build_once, cache_root, urdf_text
from sim.meshes import box_mesh, cylinder_mesh, write_obj
from sim.objects import ObjectSpec

POOL_SEED = 4242
POOL_VERSION = 1
SHAPES = ("box", "cylinder", "bag")
TEXTURE_SIZE = 256
_WORDS = ("FRESH", "ULTRA", "CLEAN", "KIDS", "PRO", "MAX", "SOFT", "ECO", "BRIGHT", "MEGA", "ROBO", "ZEN",
          "HOME", "GO", "FIX", "PURE", "NOVA", "SPARK", "DELUXE", "MINI", "BASIC", "PLUS", "WAVE", "STAR")


def pool_name(index: int) -> str:
    return f"pool-{index:04d}"


def pool_product(index: int, root: Path | None = None) -> ObjectSpec:
    """Pool product `index` (>= 0) as a sim object, its assets built on first use."""
    if index < 0:
        raise ValueError(f"pool index must be >= 0, got {index}")
    rng = np.random.default_rng([POOL_SEED, index])
    shape = SHAPES[int(rng.integers(len(SHAPES)))]
    if shape == "box":
        dims = tuple(float(v) for v in np.sort(rng.uniform([0.03, 0.05, 0.08], [0.08, 0.14, 0.24])))
    elif shape == "cylinder":
        d = float(rng.uniform(0.04, 0.1))
        dims = (d, d, float(rng.uniform(0.06, 0.24)))
    else:
        dims = (float(rng.uniform(0.015, 0.04)), float(rng.uniform(0.08, 0.18)), float(rng.uniform(0.1, 0.25)))
    mass = float(round(rng.uniform(0.02, 0.8), 3))
    texture = generated_label(rng)
    folder = _build(index, shape, dims, texture, root)
    return ObjectSpec(name=pool_name(index), urdf=str(folder / "item.urdf"), mass=mass, color=(1.0, 1.0, 1.0),
                      known=True, texture=str(folder / "texture.png"),
                      friction=0.5 if shape == "bag" else 0.7, item_type=f"pool-{shape}")


def generated_label(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """A product label (RGB): background, stripes or blocks, a logo, words."""
    img = np.empty((size, size, 3), dtype=np.uint8)
    img[:] = rng.integers(0, 256, 3)
    colour = lambda: tuple(int(v) for v in rng.integers(0, 256, 3))  # noqa: E731
    if rng.random() < 0.5:
        for _ in range(int(rng.integers(1, 5))):
            y, h = int(rng.integers(0, size)), int(rng.integers(8, size // 3))
            cv2.rectangle(img, (0, y), (size, y + h), colour(), -1)
    else:
        for _ in range(int(rng.integers(1, 4))):
            x0, y0 = (int(v) for v in rng.integers(0, size, 2))
            x1, y1 = (int(v) for v in rng.integers(0, size, 2))
            cv2.rectangle(img, (x0, y0), (x1, y1), colour(), -1)
    cx, cy = (int(v) for v in rng.integers(size // 5, 4 * size // 5, 2))
    r = int(rng.integers(size // 10, size // 4))
    if rng.random() < 0.5:
        cv2.circle(img, (cx, cy), r, colour(), -1)
    else:
        cv2.rectangle(img, (cx - r, cy - r), (cx + r, cy + r), colour(), -1)
    for k in range(int(rng.integers(1, 4))):
        word = _WORDS[int(rng.integers(len(_WORDS)))]
        scale = float(rng.uniform(0.6, 1.6))
        org = (int(rng.integers(0, size // 3)), int(rng.integers(size // 6, size)))
        cv2.putText(img, word, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour(), int(rng.integers(1, 4)))
    return img


def _build(index: int, shape: str, dims: tuple[float, float, float], texture: np.ndarray,
           root: Path | None) -> Path:
    folder = (root if root is not None else cache_root()) / "pool" / f"v{POOL_VERSION}" / pool_name(index)

    def build(tmp: Path) -> None:
        mesh = cylinder_mesh(dims[0], dims[1], dims[2]) if shape == "cylinder" else box_mesh(dims)
        write_obj(mesh, str(tmp / "visual.obj"), "texture.png")
        cv2.imwrite(str(tmp / "texture.png"), cv2.cvtColor(texture, cv2.COLOR_RGB2BGR))
        (tmp / "item.urdf").write_text(urdf_text(pool_name(index), 0.1, "visual.obj", "visual.obj"))

    return build_once(folder, "item.urdf", build)
