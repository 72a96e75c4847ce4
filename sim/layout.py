"""Geometry of the simulated work-cell: bins, where their cameras sit, the
recognition station. Plain numbers in, so the cell is built from a deployment's
locations without sim knowing anything about deployments."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class BinSpec:
    name: str
    center: tuple[float, float, float]  # inner floor centre, metres
    size: tuple[float, float]  # inner extent along x and y
    wall_height: float = 0.12
    wall_thickness: float = 0.01
    color: tuple[float, float, float, float] = (0.55, 0.55, 0.6, 1.0)

    def inner_box(self) -> tuple[np.ndarray, np.ndarray]:
        c = np.asarray(self.center, dtype=float)
        half = np.array([self.size[0] / 2, self.size[1] / 2, 0.0])
        lo = c - half
        hi = c + half
        hi[2] = c[2] + self.wall_height + 0.3  # objects may stick out above the walls
        lo[2] = c[2] - 0.02
        return lo, hi

    def contains(self, point: np.ndarray) -> bool:
        lo, hi = self.inner_box()
        p = np.asarray(point, dtype=float)
        return bool(np.all(p >= lo) and np.all(p <= hi))


@dataclass(frozen=True)
class CameraSpec:
    """An RGB-D camera: RealSense SR300-like intrinsics and a look-at pose."""

    name: str
    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 319.5
    cy: float = 239.5
    near: float = 0.05
    far: float = 2.0
    depth_noise: float = 0.0  # std dev of Gaussian depth noise, metres


def overhead_cameras(bin_spec: BinSpec, height: float = 0.75, offset: float = 0.22,
                     width: int = 640, height_px: int = 480) -> list[CameraSpec]:
    """Two cameras over a bin from opposite sides (as the ARC cell's bins), looking at its floor."""
    cx, cy, cz = bin_spec.center
    specs = []
    for i, sign in enumerate((-1.0, 1.0)):
        eye = (cx, cy + sign * offset, cz + height)
        specs.append(CameraSpec(
            name=f"{bin_spec.name}-{i}", eye=eye, target=(cx, cy, cz), up=(0.0, 1.0, 0.0),
            width=width, height=height_px, fx=615.0 * width / 640, fy=615.0 * width / 640,
            cx=(width - 1) / 2, cy=(height_px - 1) / 2,
        ))
    return specs


@dataclass(frozen=True)
class RecognitionStation:
    """Where the held object is shown to cameras looking up at it."""

    present_point: tuple[float, float, float] = (0.6, 0.0, 0.5)  # tool centre point while presenting
    camera_distance: float = 0.42  # camera below the tool centre point

    def cameras(self) -> list[CameraSpec]:
        x, y, z = self.present_point
        return [CameraSpec(name="recognition-0", eye=(x, y, z - self.camera_distance), target=(x, y, z),
                           up=(1.0, 0.0, 0.0), width=320, height=240, fx=307.5, fy=307.5, cx=159.5, cy=119.5)]


@dataclass(frozen=True)
class CellLayout:
    bins: tuple[BinSpec, ...]
    station: RecognitionStation = field(default_factory=RecognitionStation)
    home: tuple[float, float, float] = (0.6, 0.0, 0.55)  # beside the bins, out of their cameras' view

    def bin(self, name: str) -> BinSpec:
        for b in self.bins:
            if b.name == name:
                return b
        raise KeyError(f"no bin named {name!r}; bins are {[b.name for b in self.bins]}")


def default_layout() -> CellLayout:
    """A tote between two storage bins, ARC-sized (0.6 m x 0.4 m inside)."""
    return CellLayout(bins=(
        BinSpec("tote", (0.0, 0.0, 0.0), (0.6, 0.4), color=(0.2, 0.25, 0.5, 1.0)),
        BinSpec("bin-a", (0.0, 0.5, 0.0), (0.6, 0.4)),
        BinSpec("bin-b", (0.0, -0.5, 0.0), (0.6, 0.4)),
    ))
