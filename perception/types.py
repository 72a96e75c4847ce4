"""Plain data that perception takes in and hands out.

Perception imports no other pickfirst package (see docs/architecture.md): these
dataclasses are its whole vocabulary. Arrays follow the project conventions: colour is
HxWx3 uint8 RGB, depth is HxW float32 metres with 0 meaning "no reading", pixel
(u, v) = (column, row), poses are 4x4 camera-to-world transforms in metres.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SUCTION_DOWN = "suction-down"
SUCTION_SIDE = "suction-side"
GRASP_DOWN = "grasp-down"
FLUSH_GRASP = "flush-grasp"
PRIMITIVES = (SUCTION_DOWN, SUCTION_SIDE, GRASP_DOWN, FLUSH_GRASP)


@dataclass(frozen=True)
class CameraView:
    """One registered RGB-D image with its calibration."""

    color: np.ndarray  # (H, W, 3) uint8 RGB
    depth: np.ndarray  # (H, W) float32 metres, 0 = missing
    K: np.ndarray  # (3, 3) camera matrix
    cam_to_world: np.ndarray  # (4, 4) rigid transform, p_world = R p_cam + t


@dataclass(frozen=True)
class Bounds:
    """Axis-aligned world box: heightmaps cover x and y; z[0] is the floor."""

    x: tuple[float, float]
    y: tuple[float, float]
    z: tuple[float, float]

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z], dtype=np.float64)


@dataclass
class Heightmap:
    """Orthographic top-down map over `bounds`: row i covers y, column j covers x.

    Cell (row, col) has its centre at x = x0 + (col + 0.5) * resolution,
    y = y0 + (row + 0.5) * resolution. `height` is metres above bounds.z[0].
    """

    color: np.ndarray  # (R, C, 3) uint8
    height: np.ndarray  # (R, C) float32 metres above the floor
    foreground: np.ndarray  # (R, C) bool: differs from the empty-bin capture
    observed: np.ndarray  # (R, C) bool: some view measured depth here
    filled: np.ndarray  # (R, C) bool: missing depth filled in (no view saw it)
    bounds: Bounds
    resolution: float

    def cell_center(self, row: float, col: float) -> np.ndarray:
        """World (x, y, z) of a cell centre, z being the cell's height."""
        x = self.bounds.x[0] + (col + 0.5) * self.resolution
        y = self.bounds.y[0] + (row + 0.5) * self.resolution
        r = int(np.clip(round(row), 0, self.height.shape[0] - 1))
        c = int(np.clip(round(col), 0, self.height.shape[1] - 1))
        z = self.bounds.z[0] + float(self.height[r, c])
        return np.array([x, y, z])


@dataclass(frozen=True)
class SuctionProposal:
    """Where to put the suction cup, how, and how good the spot looks."""

    position: np.ndarray  # (3,) world point on the surface
    normal: np.ndarray  # (3,) unit surface normal, pointing out of the object
    primitive: str  # SUCTION_DOWN or SUCTION_SIDE
    score: float  # in [0, 1]
    pixel: tuple[int, int]  # (u, v) in the source view; (col, row) for a heightmap
    view: int = 0  # index of the source view; -1 (suction.HEIGHTMAP_VIEW) for the heightmap


@dataclass(frozen=True)
class GraspProposal:
    """A parallel-jaw grasp: centre, angle about gravity, opening."""

    position: np.ndarray  # (3,) world point between the fingers, z = the object's top there
    angle: float  # radians about world z: the direction the jaws close in, from +x
    width: float  # jaw opening, metres
    primitive: str  # GRASP_DOWN or FLUSH_GRASP
    score: float  # in [0, 1]
    pixel: tuple[int, int]  # (u, v) = (col, row) in the heightmap
    rotation_index: int = 0


@dataclass(frozen=True)
class RecognitionResult:
    """The identity decided for a held object, with the evidence behind it."""

    name: str | None  # None when nothing is plausible
    confidence: float  # posterior of `name` in [0, 1]
    candidates: list[tuple[str, float]] = field(default_factory=list)  # best first
    visual_distance: dict[str, float] = field(default_factory=dict)
    measured_mass: float | None = None  # kilograms, from the scale delta
    double_pick: bool = False  # measured mass well above the chosen item's
