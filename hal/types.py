"""Values that cross the HAL: poses, readings, frames.

Every reading carries a monotonic timestamp (seconds, from the backend's clock: wall
monotonic for real devices, simulated time for the pybullet cell), so a consumer can
tell a fresh reading from a stale one.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Pose:
    """Position in metres and orientation as a unit quaternion (x, y, z, w)."""

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    @staticmethod
    def from_arrays(position, orientation=(0.0, 0.0, 0.0, 1.0)) -> "Pose":
        p = tuple(float(v) for v in np.asarray(position, dtype=float).reshape(3))
        q = np.asarray(orientation, dtype=float).reshape(4)
        n = float(np.linalg.norm(q))
        if not np.isfinite(n) or n < 1e-9:
            raise ValueError(f"orientation {tuple(q)} is not a quaternion")
        return Pose(p, tuple(float(v) for v in q / n))  # type: ignore[arg-type]

    @property
    def xyz(self) -> np.ndarray:
        return np.asarray(self.position, dtype=float)

    def distance_to(self, other: "Pose") -> float:
        return float(np.linalg.norm(self.xyz - other.xyz))

    def angle_to(self, other: "Pose") -> float:
        """Rotation angle (radians) between the two orientations."""
        d = abs(float(np.dot(self.orientation, other.orientation)))
        return 2.0 * float(np.arccos(min(1.0, d)))


@dataclass(frozen=True)
class ToolSpec:
    """A tool on the arm's flange as the deployment declares it (`[tools.NAME]`).

    `device` names the deployment device the tool carries (the suction cup, the jaws; None:
    none, a probe); `tcp` is its tool centre point in the flange frame (z along the tool,
    pointing out of it); `mass` in kg; `extent` the (x, y, length) box from the TCP back to
    the flange that the safety layer keeps in the workspace (None: the TCP alone);
    `change_at` where the arm goes to change to this tool (a tool stand, a spot clear of
    the bins to flip a cup; None: where it is, at travel height)."""

    name: str
    device: str | None = None
    tcp: Pose = Pose((0.0, 0.0, 0.0))
    mass: float = 0.0
    extent: tuple[float, float, float] | None = None
    change_at: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class GuardedMoveResult:
    """Outcome of a move that stops on contact."""

    hit: bool
    pose: Pose  # where the tool stopped
    travelled: float  # metres moved along the path


@dataclass(frozen=True)
class SuctionReading:
    vacuum_kpa: float  # vacuum below ambient, kPa (0 = none)
    sealed: bool  # the controller's object-detected / seal flag
    on: bool
    timestamp: float


@dataclass(frozen=True)
class GripperReading:
    width: float  # finger opening, metres
    object_detected: bool
    timestamp: float


@dataclass(frozen=True)
class ScaleReading:
    """A weight. Grams, as scales report (the HAL contract); `.kilograms` for SI."""

    grams: float
    stable: bool
    timestamp: float

    @property
    def kilograms(self) -> float:
        return self.grams / 1000.0


@dataclass(frozen=True)
class Intrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class RGBDFrame:
    """One registered colour + depth capture with its calibration."""

    color: np.ndarray  # (H, W, 3) uint8 RGB
    depth: np.ndarray  # (H, W) float32 metres, 0 = missing
    intrinsics: Intrinsics
    cam_to_world: np.ndarray  # (4, 4)
    timestamp: float
    serial: str


@dataclass(frozen=True)
class ProductItem:
    """One catalog entry: what the recognizer matches against."""

    name: str
    mass: float  # kilograms
    images: list[np.ndarray] = field(default_factory=list)  # product images, RGB
    known: bool = True  # seen in training (the paper's known/novel split)
