"""Tool poses for the primitives: pure geometry, no devices."""
from __future__ import annotations

import numpy as np

from hal.types import Pose

DOWN = np.array([0.0, 0.0, -1.0])
DOWN_ORIENTATION = (1.0, 0.0, 0.0, 0.0)  # the tool pointing down: half a turn about x


def orientation_for_axis(axis: np.ndarray) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) turning the tool's +z onto `axis` (the approach direction):
    the tool pointing down (`DOWN_ORIENTATION`) tilted the shortest way onto `axis`.

    Measured from pointing down, an approach a little off vertical is a little turn from
    the travel pose, whichever way it leans, so turning to point down on the way up only
    levels what the cup holds. (Measured from the tool's +z, an axis leaning towards +-x is
    half a turn about z away from pointing down: the rise would spin the held object about
    the cup through its neighbours.)"""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    c = float(np.dot(DOWN, a))
    if c < -1.0 + 1e-9:  # straight up: half a turn from down, about y
        tilt = np.array([0.0, 1.0, 0.0, 0.0])
    else:
        v = np.cross(DOWN, a)
        tilt = np.array([v[0], v[1], v[2], 1.0 + c])
        tilt /= np.linalg.norm(tilt)
    return _product(tilt, DOWN_ORIENTATION)


def _product(q1, q2) -> tuple[float, float, float, float]:
    """Hamilton product q1 q2 of quaternions (x, y, z, w): q2 first, then q1."""
    x1, y1, z1, w1 = (float(v) for v in q1)
    x2, y2, z2, w2 = (float(v) for v in q2)
    return (w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2)


def tool_axis(orientation) -> np.ndarray:
    """The approach direction (the tool's +z) of a tool at `orientation` (x, y, z, w)."""
    x, y, z, w = (float(v) for v in orientation)
    return np.array([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)])


def pose_along(point: np.ndarray, axis: np.ndarray, offset: float) -> Pose:
    """The tool at `point` moved `offset` metres back against the approach `axis`."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    return Pose.from_arrays(np.asarray(point, dtype=float) - offset * a, orientation_for_axis(a))


def above(point: np.ndarray, z: float, axis: np.ndarray = DOWN) -> Pose:
    p = np.asarray(point, dtype=float).copy()
    p[2] = z
    return Pose.from_arrays(p, orientation_for_axis(axis))


def turned_about_z(orientation, angle: float) -> tuple[float, float, float, float]:
    """`orientation` (x, y, z, w) turned by `angle` radians about the world's z axis."""
    return _product((0.0, 0.0, float(np.sin(angle / 2)), float(np.cos(angle / 2))), orientation)
