"""Segment the held object in a recognition camera's image, from depth alone.

The recognition cameras look up at the tool; the object hangs between them and the
tool centre point (the suction cup's lip). Every pixel closer to the camera than the
tool centre point's depth (minus a small margin) is the object; the tool itself is
behind it. No background capture is needed.
"""
from __future__ import annotations

import numpy as np

from perception.errors import PerceptionInputError
from perception.geometry import invert_pose, transform_points, validate_view
from perception.types import CameraView


def held_object_mask(view: CameraView, tcp_world: np.ndarray, margin: float = 0.003) -> np.ndarray:
    """(H, W) bool: pixels of whatever hangs below the tool centre point."""
    view = validate_view(view)
    tcp = np.asarray(tcp_world, dtype=np.float64).reshape(3)
    tcp_cam = transform_points(tcp, invert_pose(view.cam_to_world))
    if tcp_cam[2] <= 0:
        raise PerceptionInputError("tcp_world: the tool centre point is behind the camera")
    depth = view.depth
    return (depth > 0) & (depth < tcp_cam[2] - margin)


def crop(image: np.ndarray, mask: np.ndarray, pad: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """The bounding box of `mask` (padded) cut out of image and mask."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        raise PerceptionInputError("mask: empty, nothing to crop")
    r0, r1 = max(rows[0] - pad, 0), min(rows[-1] + pad + 1, mask.shape[0])
    c0, c1 = max(cols[0] - pad, 0), min(cols[-1] + pad + 1, mask.shape[1])
    return image[r0:r1, c0:c1], mask[r0:r1, c0:c1]
