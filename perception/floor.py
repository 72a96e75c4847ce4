"""Each camera's own estimate of the bin floor, measured on its empty-bin capture.

Why: calibrations drift. In the ARC 2017 two-view sample the two cameras put the same
floor 4.5 cm below and 3.7 cm above the recorded bin position, one of them tilted by
about 5 degrees. Max-fusion of such views lifts every object by the worse camera's
error. Measuring each camera's floor plane on its background capture and taking heights
relative to that plane makes the cameras agree on object heights (and on the floor),
at the price of trusting that the bin floor really is flat and level at z_min.
"""
from __future__ import annotations

import math
import threading
from collections import OrderedDict

import numpy as np

from perception._linear import PixelFunctionals
from perception.errors import PerceptionInputError
from perception.geometry import validate_bounds, validate_pose, validate_view
from perception.types import Bounds, CameraView

#: Fewer supporting floor points than this and no plane is returned.
MIN_FLOOR_POINTS = 50


def estimate_floor_plane(
    background: CameraView, bounds: Bounds, inner_fraction: float = 0.6, stride: int = 8
) -> np.ndarray | None:
    """Floor plane (a, b, c) seen by this camera, or None when there is too little floor.

    The floor's height above bounds.z[0] at world (x, y) is a (x - xc) + b (y - yc) + c,
    (xc, yc) being the centre of the bounds. Fit: the background's valid pixels on a
    `stride` grid whose points fall inside the central `inner_fraction` of the x-y
    bounds (floor, away from the walls); start from the points within 1 cm of the most
    populated 5 mm height band, then four least-squares rounds, each keeping the points
    whose residual is under max(4 mm, 3 x 1.4826 x median residual of the kept ones).
    """
    bounds = validate_bounds(bounds)
    bg = validate_view(background, "background")
    if int(stride) != stride or stride < 1:
        raise PerceptionInputError(f"stride: expected a positive integer, got {stride}")
    if not 0 < inner_fraction <= 1:
        raise PerceptionInputError(f"inner_fraction: expected a value in (0, 1], got {inner_fraction}")
    return _fit_floor_plane(bg, bounds, inner_fraction, int(stride))


def _fit_floor_plane(bg: CameraView, bounds: Bounds, inner_fraction: float, stride: int) -> np.ndarray | None:
    """estimate_floor_plane on already validated inputs."""
    h_img, w_img = bg.depth.shape
    grid = (np.arange(0, h_img, stride)[:, None] * w_img + np.arange(0, w_img, stride)[None, :]).ravel()
    dflat = bg.depth.ravel()
    idx = grid[dflat[grid] > 0]
    lin = PixelFunctionals(bg.K, bg.cam_to_world, bg.depth.shape)
    xc, yc = (bounds.x[0] + bounds.x[1]) / 2.0, (bounds.y[0] + bounds.y[1]) / 2.0
    x = lin.at(dflat, idx, (1.0, 0.0, 0.0), -xc).astype(np.float64)
    y = lin.at(dflat, idx, (0.0, 1.0, 0.0), -yc).astype(np.float64)
    h = lin.at(dflat, idx, (0.0, 0.0, 1.0), -bounds.z[0]).astype(np.float64)
    hx = (bounds.x[1] - bounds.x[0]) * inner_fraction / 2.0
    hy = (bounds.y[1] - bounds.y[0]) * inner_fraction / 2.0
    inner = (np.abs(x) < hx) & (np.abs(y) < hy)
    x, y, h = x[inner], y[inner], h[inner]
    if h.size < MIN_FLOOR_POINTS:
        return None
    # Start from the most populated 5 mm height band (the floor dominates the middle of
    # an empty bin; a median would be dragged by anything else there), then refit.
    counts, edges = np.histogram(h, bins=max(1, int(np.ceil((h.max() - h.min()) / 0.005))))
    mode = 0.5 * (edges[np.argmax(counts)] + edges[np.argmax(counts) + 1])
    keep = np.abs(h - mode) < 0.01
    coef = None
    for _ in range(4):
        n = int(keep.sum())
        if n < MIN_FLOOR_POINTS:
            return None
        A = np.stack([x[keep], y[keep], np.ones(n)], axis=1)
        coef, *_ = np.linalg.lstsq(A, h[keep], rcond=None)
        r = np.abs(h - (coef[0] * x + coef[1] * y + coef[2]))
        keep = r < max(0.004, 3.0 * 1.4826 * float(np.median(r[keep])))
    return coef


#: Entries of the floor-fit cache (one per camera and background capture in use).
_FIT_CACHE_SIZE = 32
_fit_cache: OrderedDict = OrderedDict()
_fit_lock = threading.Lock()


def _fit_key(bg: CameraView, bounds: Bounds, inner_fraction: float, stride: int) -> tuple:
    """Everything `_fit_floor_plane` reads: the stride-grid depth samples, K, pose, bounds."""
    samples = np.ascontiguousarray(bg.depth[::stride, ::stride]).tobytes()
    return (samples, bg.depth.shape, np.asarray(bg.K, np.float64).tobytes(),
            np.asarray(bg.cam_to_world, np.float64).tobytes(), bounds.x, bounds.y, bounds.z,
            float(inner_fraction), int(stride))


def _cached_floor_correction(bg: CameraView, bounds: Bounds, inner_fraction: float = 0.6,
                             stride: int = 8) -> np.ndarray | None:
    """`floor_correction` on validated inputs, memoised on exactly the data the fit reads.

    The plane fit only looks at the background's depth on the `stride` grid (4800
    samples for 640 x 480 at stride 8), its K and pose, and the bounds; the cache key is
    those bytes, so a changed background or pose can never reuse a stale correction,
    and the same (camera, background) pair is fitted once. About 20 us per lookup
    against ~0.5 ms per fit.
    """
    key = _fit_key(bg, bounds, inner_fraction, stride)
    with _fit_lock:
        if key in _fit_cache:
            _fit_cache.move_to_end(key)
            hit = _fit_cache[key]
            return None if hit is None else hit.copy()
    correction = _correction_from_plane(_fit_floor_plane(bg, bounds, inner_fraction, stride), bounds)
    with _fit_lock:
        _fit_cache[key] = correction
        while len(_fit_cache) > _FIT_CACHE_SIZE:
            _fit_cache.popitem(last=False)
    return None if correction is None else correction.copy()


def floor_correction(background: CameraView, bounds: Bounds, inner_fraction: float = 0.6,
                     stride: int = 8) -> np.ndarray | None:
    """Rigid 4x4 world correction C that puts this camera's floor at z = bounds.z[0].

    C rotates the fitted floor normal (-a, -b, 1) onto +z about the fitted floor point
    above the bounds centre and moves that point down (or up) to z_min; left-multiply
    a pose with it (`corrected_view`). Applying the same C to every capture of one
    camera makes its heights, suction points and bounds tests agree with the bin's
    recorded position. None when `estimate_floor_plane` finds too little floor.
    Memoised per (camera, background): see `_cached_floor_correction`.
    """
    bounds = validate_bounds(bounds)
    bg = validate_view(background, "background")
    if isinstance(stride, bool) or int(stride) != stride or stride < 1:
        raise PerceptionInputError(f"stride: expected a positive integer, got {stride}")
    if not 0 < inner_fraction <= 1:
        raise PerceptionInputError(f"inner_fraction: expected a value in (0, 1], got {inner_fraction}")
    return _cached_floor_correction(bg, bounds, float(inner_fraction), int(stride))


def _correction_from_plane(plane: np.ndarray | None, bounds: Bounds) -> np.ndarray | None:
    if plane is None:
        return None
    a, b, c = (float(q) for q in plane)
    xc, yc = (bounds.x[0] + bounds.x[1]) / 2.0, (bounds.y[0] + bounds.y[1]) / 2.0
    n = np.array([-a, -b, 1.0]) / math.sqrt(a * a + b * b + 1.0)
    ez = np.array([0.0, 0.0, 1.0])
    axis = np.cross(n, ez)
    s, cos = float(np.linalg.norm(axis)), float(n @ ez)
    if s < 1e-12:
        R = np.eye(3)
    else:
        k = axis / s
        kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
        R = np.eye(3) + s * kx + (1.0 - cos) * (kx @ kx)
    pivot = np.array([xc, yc, bounds.z[0] + c])
    C = np.eye(4)
    C[:3, :3] = R
    C[:3, 3] = np.array([xc, yc, bounds.z[0]]) - R @ pivot
    return C


def corrected_view(view: CameraView, correction: np.ndarray | None) -> CameraView:
    """The same capture with cam_to_world replaced by correction @ cam_to_world."""
    view = validate_view(view, "view")
    if correction is None:
        return view
    return _with_pose(view, validate_pose(correction, "correction"))


def _with_pose(view: CameraView, correction: np.ndarray | None) -> CameraView:
    if correction is None:
        return view
    return CameraView(color=view.color, depth=view.depth, K=view.K, cam_to_world=correction @ view.cam_to_world)
