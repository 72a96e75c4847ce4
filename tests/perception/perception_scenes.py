"""Synthetic scenes for the perception tests: a tiny exact ray caster.

Synthetic scenes are rendered by intersecting each pixel's ray with axis-aligned boxes
and a horizontal floor (slab method), so the true depth, surface and normal of every
pixel are known exactly.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.geometry import intrinsics_matrix
from perception.types import Bounds, CameraView

ARC_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "arc2017"

# A 320 x 240 camera keeps the synthetic tests fast; fx = 300 is about an SR300 at half size.
W, H = 320, 240
K_SMALL = intrinsics_matrix(300.0, 300.0, 159.5, 119.5)
FLOOR_RGB = (200, 60, 50)


@dataclass
class Box:
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    rgb: tuple[int, int, int] = (30, 60, 220)


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """cam_to_world of a camera at `eye` whose optical axis (+z) points at `target`."""
    eye, target, up = (np.asarray(a, float) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    if abs(z @ up) > 0.99:  # looking straight down: image up = world +y
        up = np.array([0.0, 1.0, 0.0])
    x = np.cross(z, up)  # image x (right)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # image y (down)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def top_down(x: float, y: float, height: float) -> np.ndarray:
    """cam_to_world of a camera at (x, y, height) looking straight down (-z)."""
    T = np.eye(4)
    T[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    T[:3, 3] = (x, y, height)
    return T


def render(T: np.ndarray, boxes=(), floor_z: float | None = 0.0, K: np.ndarray = K_SMALL,
           shape=(H, W)) -> tuple[CameraView, np.ndarray]:
    """Exact depth and colour of floor + boxes; also the surface id (-1 none, 0 floor, i+1 box i)."""
    h, w = shape
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    d = rays @ T[:3, :3].T  # world direction per pixel, scaled so that t = camera depth
    o = T[:3, 3]
    best = np.full(shape, np.inf)
    sid = np.full(shape, -1)
    if floor_z is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (floor_z - o[2]) / d[..., 2]
        hit = np.isfinite(t) & (t > 0)
        best[hit] = t[hit]
        sid[hit] = 0
    for i, b in enumerate(boxes):
        lo, hi = np.asarray(b.lo, float), np.asarray(b.hi, float)
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo - o) / d
            t2 = (hi - o) / d
        tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
        hit = (tmax >= np.maximum(tmin, 0)) & (tmin > 0) & (tmin < best)
        best[hit] = tmin[hit]
        sid[hit] = i + 1
    depth = np.where(np.isfinite(best), best, 0.0).astype(np.float32)
    color = np.zeros(shape + (3,), np.uint8)
    color[sid == 0] = FLOOR_RGB
    for i, b in enumerate(boxes):
        color[sid == i + 1] = b.rgb
    return CameraView(color=color, depth=depth, K=K, cam_to_world=T), sid


def bounds_around(cx: float, cy: float, half_x: float, half_y: float, z0: float = 0.0, z1: float = 0.3) -> Bounds:
    return Bounds(x=(cx - half_x, cx + half_x), y=(cy - half_y, cy + half_y), z=(z0, z1))
