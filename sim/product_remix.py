"""Remixed products: new training identities made of the known ARC items' real print.

The generated pool (`sim.product_pool`) gives hundreds of identities, but its labels are
flat blocks of uniformly random colour on boxes and cylinders, unlike the scanned print
on irregular shapes of the ARC items; features learnt on it transfer poorly to novel
ARC items (docs/recognition-nets.md). A remix keeps what is real and changes who it is:
the mesh of a *known* ARC item, dressed in its own texture with the hues turned by 40
to 320 degrees and the saturation and brightness scaled (a grey print tinted). (Another item's texture on the
base's atlas, or the atlas turned, mostly lands the atlas's black padding on the shape:
tried, and left out.) Only known items are used: nothing of a novel ARC item enters
training.

Remix `i` of a given list of bases is always the same product (its own generator,
seeded by `[REMIX_SEED, i]`); its assets (a URDF pointing at the base's meshes, and
the remixed texture) are built once in `sim.item_assets.cache_root()/remix`, keyed by
the base's prepared folder, so the studio renders are cached beside them.
"""
from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from sim.item_assets import build_once, cache_root
from sim.objects import ObjectSpec

REMIX_SEED = 4343
REMIX_VERSION = 1
#: Hue turn (degrees) of a remix's texture: far enough from the donor's own colours.
HUE_TURN_DEG = (40.0, 320.0)
SATURATION_SCALE = (0.6, 1.4)
VALUE_SCALE = (0.75, 1.2)
GREY_SATURATION = 40.0  # of 255
_MESH = re.compile(r'filename="([^"]+)"')


def remix_name(index: int) -> str:
    return f"remix-{index:04d}"


def remix_product(index: int, bases: Sequence[ObjectSpec], root: Path | None = None) -> ObjectSpec:
    """Remix `index` (>= 0) of `bases` (known ARC items with textures) as a sim object."""
    if index < 0:
        raise ValueError(f"remix index must be >= 0, got {index}")
    bases = [b for b in bases if b.texture is not None and b.known]
    if not bases:
        raise ValueError("remix products need at least one known item with a texture")
    rng = np.random.default_rng([REMIX_SEED, index])
    base = bases[index % len(bases)]
    texture = remix_texture(cv2.cvtColor(cv2.imread(base.texture), cv2.COLOR_BGR2RGB), rng)
    mass = float(round(rng.uniform(0.02, 0.8), 3))
    folder = _build(index, base, texture, root)
    return replace(base, name=remix_name(index), urdf=str(folder / "item.urdf"), mass=mass,
                   texture=str(folder / "texture.png"), photo=None, transparent=False, seal_tag=None,
                   known=True, item_type=f"remix-{base.item_type}")


def remix_texture(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """`rgb` (H, W, 3 uint8) with its hues turned and its saturation and brightness
    scaled; a mostly grey print (mean saturation under `GREY_SATURATION`), whose hue
    turns change nothing, is tinted with a random colour instead."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV).astype(np.float32)
    grey = float(hsv[..., 1].mean()) < GREY_SATURATION
    turn = rng.uniform(*HUE_TURN_DEG) / 2.0  # OpenCV's hue runs 0..180
    hsv[..., 0] = np.mod(hsv[..., 0] + turn, 180.0)
    hsv[..., 1] = np.clip(hsv[..., 1] * rng.uniform(*SATURATION_SCALE), 0, 255)
    hsv[..., 2] = np.clip(hsv[..., 2] * rng.uniform(*VALUE_SCALE), 0, 255)
    out = cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)
    if grey:
        tint = cv2.cvtColor(np.uint8([[[rng.integers(180), rng.integers(100, 220), 255]]]), cv2.COLOR_HSV2RGB)[0, 0]
        out = (out.astype(np.float32) * (tint.astype(np.float32) / 255.0)).astype(np.uint8)
    return out


def _build(index: int, base: ObjectSpec, texture: np.ndarray, root: Path | None) -> Path:
    key = hashlib.sha1(f"{base.urdf}".encode()).hexdigest()[:12]
    folder = (root if root is not None else cache_root()) / "remix" / f"v{REMIX_VERSION}" / f"{remix_name(index)}-{key}"
    base_dir = Path(base.urdf).parent

    def build(tmp: Path) -> None:
        urdf = Path(base.urdf).read_text()
        urdf = _MESH.sub(lambda m: f'filename="{(base_dir / m.group(1)).resolve()}"', urdf)
        (tmp / "item.urdf").write_text(urdf)
        cv2.imwrite(str(tmp / "texture.png"), cv2.cvtColor(texture, cv2.COLOR_RGB2BGR))

    return build_once(folder, "item.urdf", build)
