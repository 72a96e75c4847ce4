"""Per-pixel surface normals of an organised point cloud, oriented towards the camera.

Why not PCA over k neighbours (the ARC baseline's `pcnormals(..., 50)`)? An
eigen-decomposition per pixel costs far more than the 50 ms budget for a 640x480 view.
An organised cloud gives neighbours for free: the cross product of the vertical and
horizontal tangents of a lightly smoothed cloud estimates the same local plane,
vectorised over the image. The smoothing (a box mean over valid pixels) and a tangent
baseline of a few pixels keep ~1 mm sensor noise from dominating at ~1 mm pixel pitch.
Work is done on separate x, y, z planes: contiguous arrays are several times faster
than strided (H, W, 3) channels.
"""
from __future__ import annotations

import cv2
import numpy as np

from perception.errors import PerceptionInputError

#: Box size (pixels) of the point smoothing before differencing.
SMOOTH_PX = 5
#: Half-baseline (pixels) of the central-difference tangents.
BASELINE_PX = 2


def normals_from_planes(
    x: np.ndarray, y: np.ndarray, z: np.ndarray, valid: np.ndarray,
    smooth_px: int = SMOOTH_PX, baseline_px: int = BASELINE_PX,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Camera-frame unit normals (nx, ny, nz) and their validity from coordinate planes.

    x, y, z: (H, W) float32 camera-frame coordinates, 0 (not NaN) where `valid` is
    False. Tangents t_u, t_v are central differences over +-`baseline_px` of the
    valid-weighted `smooth_px` box mean; n = t_v x t_u / |t_v x t_u|, then negated where
    n . p > 0 so that every normal points towards the camera (n . (-p) > 0, out of the
    visible surface). A normal is valid where the pixel and its four tangent neighbours
    have depth and the cross product is non-zero; invalid normals are 0.
    """
    h, w = valid.shape
    b = int(baseline_px)
    nx, ny, nz = (np.zeros((h, w), np.float32) for _ in range(3))
    nvalid = np.zeros((h, w), bool)
    if h <= 2 * b or w <= 2 * b:
        return nx, ny, nz, nvalid
    if smooth_px > 1:
        k = (int(smooth_px), int(smooth_px))
        cnt = cv2.boxFilter(valid.astype(np.float32), -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT)
        np.maximum(cnt, 1.0, out=cnt)  # only used where the centre is valid, so cnt >= 1
        inv = np.reciprocal(cnt)
        planes = [cv2.boxFilter(c, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT) * inv for c in (x, y, z)]
    else:
        planes = [x, y, z]
    sx, sy, sz = planes
    inner = (slice(b, h - b), slice(b, w - b))
    right, left = (slice(b, h - b), slice(2 * b, w)), (slice(b, h - b), slice(0, w - 2 * b))
    down, up = (slice(2 * b, h), slice(b, w - b)), (slice(0, h - 2 * b), slice(b, w - b))
    ux, uy, uz = (c[right] - c[left] for c in planes)
    vx, vy, vz = (c[down] - c[up] for c in planes)
    cx = vy * uz - vz * uy
    cy = vz * ux - vx * uz
    cz = vx * uy - vy * ux
    norm2 = cx * cx + cy * cy + cz * cz
    ok = valid[inner] & valid[right] & valid[left] & valid[down] & valid[up] & (norm2 > 0)
    # Scale = 1/|c|, negated where c . p > 0 (facing away from the camera); 0 if not ok.
    facing = cx * sx[inner] + cy * sy[inner] + cz * sz[inner]
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(ok, 1.0 / np.sqrt(norm2), np.float32(0.0)).astype(np.float32, copy=False)
    scale[facing > 0] *= -1.0
    nx[inner] = cx * scale
    ny[inner] = cy * scale
    nz[inner] = cz * scale
    nvalid[inner] = ok
    return nx, ny, nz, nvalid


def estimate_normals(points_cam: np.ndarray, smooth_px: int = SMOOTH_PX, baseline_px: int = BASELINE_PX) -> np.ndarray:
    """Unit normals (H, W, 3) float32 of an organised camera-frame cloud; NaN where unknown.

    points_cam: (H, W, 3), NaN where missing (as `geometry.backproject` returns). See
    `normals_from_planes` for the method; normals point towards the camera. NaN where
    the pixel or a tangent neighbour (+-`baseline_px`) has no point, and on that border.
    """
    if not isinstance(points_cam, np.ndarray) or points_cam.ndim != 3 or points_cam.shape[2] != 3:
        raise PerceptionInputError(
            f"points_cam: expected an (H, W, 3) organised point cloud, got {getattr(points_cam, 'shape', None)}"
        )
    if int(smooth_px) != smooth_px or smooth_px < 1 or smooth_px % 2 == 0:
        raise PerceptionInputError(f"smooth_px: expected an odd integer >= 1, got {smooth_px}")
    if int(baseline_px) != baseline_px or baseline_px < 1:
        raise PerceptionInputError(f"baseline_px: expected an integer >= 1, got {baseline_px}")
    pts = np.asarray(points_cam, dtype=np.float32)
    valid = np.isfinite(pts).all(axis=2)
    planes = [np.where(valid, pts[..., i], np.float32(0.0)) for i in range(3)]
    nx, ny, nz, ok = normals_from_planes(*planes, valid, smooth_px, baseline_px)
    out = np.stack([nx, ny, nz], axis=-1)
    out[~ok] = np.nan
    return out
