"""Straightforward reference implementations of the fusion and the suction baseline.

These follow the documented rules line by line with whole-image float64 numpy and no
caching, precomputed tables, scratch buffers or bit tricks: the benchmarks time the
optimised functions against them in the same run, and the tests check that both give
the same maps (up to float32 rounding at cell boundaries). Not for production use.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from perception.floor import _correction_from_plane, corrected_view, estimate_floor_plane
from perception.geometry import backproject, transform_points, validate_bounds, validate_view
from perception.heightmap import foreground_mask
from perception.registration import register_bin_cameras
from perception.types import Heightmap


def _drop_small_blobs(mask: np.ndarray, min_cells: int) -> np.ndarray:
    if min_cells <= 1 or not mask.any():
        return mask
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    for i in range(1, n):  # per component, not per pixel
        keep[i] = stats[i, cv2.CC_STAT_AREA] >= min_cells
    return keep[labels]


def fuse_heightmap_reference(views, backgrounds, bounds, resolution=0.002, fill_missing_height=0.03,
                             min_blob_cells=50, *, level_floor=True, register=True, floor_margin=0.01,
                             color_threshold=0.3,
                             depth_threshold=0.02, fill_requires_color=True) -> Heightmap:
    """`heightmap.fuse_heightmap`, the plain way: one view at a time, float64 world points."""
    bounds = validate_bounds(bounds)
    x0, y0, z0 = bounds.x[0], bounds.y[0], bounds.z[0]
    cols = int(round((bounds.x[1] - x0) / resolution))
    rows = int(round((bounds.y[1] - y0) / resolution))
    n = rows * cols
    height = np.zeros(n)
    top = np.full(n, -np.inf)
    color = np.zeros((n, 3), np.uint8)
    foreground = np.zeros(n, bool)
    missing = np.zeros(n, bool)
    t_color = int(math.ceil(color_threshold * 255.0 - 1e-9))

    def cells(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = np.floor((points[:, 0] - x0) / resolution)
        r = np.floor((points[:, 1] - y0) / resolution)
        ok = np.isfinite(c) & np.isfinite(r) & (c >= 0) & (c < cols) & (r >= 0) & (r < rows)
        return ok, (r * cols + c)[ok].astype(np.int64)

    registration = None
    if level_floor and register and backgrounds is not None and len(views) > 1:
        registration = register_bin_cameras(backgrounds, bounds)  # the method itself, not re-derived here
    for i, view in enumerate(views):
        view = validate_view(view, f"views[{i}]")
        bg = None if backgrounds is None else validate_view(backgrounds[i], f"backgrounds[{i}]")
        if registration is not None:
            view, bg = corrected_view(view, registration.corrections[i]), corrected_view(bg, registration.corrections[i])
        elif level_floor and bg is not None:
            correction = _correction_from_plane(estimate_floor_plane(bg, bounds), bounds)  # fitted afresh
            view, bg = corrected_view(view, correction), corrected_view(bg, correction)
        pts = transform_points(backproject(view.depth, view.K).astype(np.float64), view.cam_to_world).reshape(-1, 3)
        ok, cell = cells(pts)
        h = pts[ok, 2] - z0
        rgb = view.color.reshape(-1, 3)[ok]
        # Colour of the highest point: sort by height, the last write to a cell wins.
        order = np.argsort(h, kind="stable")
        better = h[order] > top[cell[order]]
        idx = order[better]
        np.maximum.at(top, cell, h)
        color[cell[idx]] = rgb[idx]
        if bg is not None:
            fg = foreground_mask(view, bg, color_threshold, depth_threshold).reshape(-1)[ok] & (h > 0)
        else:
            fg = h > floor_margin
        view_height = np.zeros(n)
        np.maximum.at(view_height, cell[fg], h[fg])
        kept = _drop_small_blobs((view_height > 0).reshape(rows, cols), min_blob_cells).reshape(-1)
        view_height[~kept] = 0.0
        height = np.maximum(height, view_height)
        foreground |= kept
        if bg is not None:
            gap = (view.depth == 0) & (bg.depth > 0)
            if fill_requires_color:
                diff = np.abs(view.color.astype(np.int16) - bg.color.astype(np.int16))
                gap &= (diff >= t_color).any(axis=2)
            bpts = transform_points(backproject(bg.depth, bg.K).astype(np.float64), bg.cam_to_world).reshape(-1, 3)
            mok, mcell = cells(bpts[gap.reshape(-1)])
            missing[mcell] = True
    observed = np.isfinite(top)
    height = np.clip(height, 0.0, bounds.z[1] - z0)
    filled = _drop_small_blobs((missing & ~observed).reshape(rows, cols), min_blob_cells)
    height = height.reshape(rows, cols).astype(np.float32)
    height[filled] = min(fill_missing_height, bounds.z[1] - z0)
    return Heightmap(color=color.reshape(rows, cols, 3), height=height, foreground=foreground.reshape(rows, cols),
                     observed=observed.reshape(rows, cols), filled=filled, bounds=bounds, resolution=resolution)


def _box_mean(a: np.ndarray, k: int) -> np.ndarray:
    """Mean over a k x k window (reflected borders) from an integral image, float64."""
    r = k // 2
    p = np.pad(a, r, mode="symmetric")
    s = np.zeros((p.shape[0] + 1, p.shape[1] + 1))
    s[1:, 1:] = p.cumsum(0).cumsum(1)
    h, w = a.shape
    return (s[k:k + h, k:k + w] - s[:h, k:k + w] - s[k:k + h, :w] + s[:h, :w]) / (k * k)


def suction_affordance_reference(view, background=None, foreground=None, *, window=25, sigma=7.0,
                                 smooth_px=5, baseline_px=2) -> np.ndarray:
    """The suction affordance map of `suction.suction_affordance`, plain float64 numpy.

    (H, W, 3) clouds, np.cross normals, integral-image box statistics; returns the
    affordance map only.
    """
    view = validate_view(view)
    d = view.depth.astype(np.float64)
    h, w = d.shape
    if foreground is not None:
        fg = np.asarray(foreground, bool)
    elif background is not None:
        fg = foreground_mask(view, background)
    else:
        fg = np.ones((h, w), bool)
    valid = d > 0
    pts = np.nan_to_num(backproject(view.depth, view.K).astype(np.float64))  # zeros where missing
    # Valid-weighted 5 x 5 box mean of the cloud (zero borders).
    k, r = smooth_px, smooth_px // 2
    vpad = np.pad(valid.astype(np.float64), r)
    cnt = sum(vpad[i:i + h, j:j + w] for i in range(k) for j in range(k))
    sm = np.zeros_like(pts)
    for c in range(3):
        ppad = np.pad(pts[..., c], r)
        sm[..., c] = sum(ppad[i:i + h, j:j + w] for i in range(k) for j in range(k)) / np.maximum(cnt, 1.0)
    b = baseline_px
    n = np.zeros_like(pts)
    ok = np.zeros((h, w), bool)
    tu = sm[b:-b, 2 * b:] - sm[b:-b, :-2 * b]
    tv = sm[2 * b:, b:-b] - sm[:-2 * b, b:-b]
    cr = np.cross(tv, tu)
    norm = np.linalg.norm(cr, axis=-1)
    inner_ok = (valid[b:-b, b:-b] & valid[b:-b, 2 * b:] & valid[b:-b, :-2 * b] & valid[2 * b:, b:-b]
                & valid[:-2 * b, b:-b] & (norm > 0))
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = cr / norm[..., None]
    facing = np.sum(unit * sm[b:-b, b:-b], axis=-1) > 0
    unit[facing] *= -1
    n[b:-b, b:-b] = np.where(inner_ok[..., None], unit, 0.0)
    ok[b:-b, b:-b] = inner_ok
    valid_fg = fg & ok
    N = n * valid_fg[..., None]
    s = np.zeros((h, w))
    for c in range(3):
        mean = _box_mean(N[..., c], window)
        var = np.maximum(_box_mean(N[..., c] ** 2, window) - mean ** 2, 0.0)
        s += np.sqrt(var)
    s /= 3.0
    aff = 1.0 - s / s.max() if s.max() > 1e-12 else np.ones((h, w))
    aff *= valid_fg
    if sigma > 0:
        ksize = 2 * int(math.ceil(3.0 * sigma)) + 1
        aff = cv2.GaussianBlur(aff, (ksize, ksize), float(sigma), borderType=cv2.BORDER_REPLICATE)
        aff *= valid_fg
    return np.clip(aff, 0.0, 1.0).astype(np.float32)
