"""Suction affordance: the geometric baseline of Zeng et al. (ARC 2017), per camera view.

A suction cup seals on a locally flat, smooth patch. The authors' baseline scores that
directly: compute surface normals of the foreground point cloud, measure how much they
vary over a 25 x 25 pixel window, and call low variance good. Their learned FCN replaced
it in the competition system, but the baseline needs no training data and is what this
package ships. Steps (see docs/perception.md for the exact rules):

1. points = back-projected depth; normals oriented towards the camera (the published
   `predict.m` flips them away from the sensor; orientation does not change the
   variance but does matter for the approach direction, so this is fixed here).
2. N = camera-frame normal map, 0 outside the valid foreground (as the original, so
   the foreground's rim scores low: the cup would overhang).
3. s = mean over x, y, z of the local standard deviation of N in a 25 x 25 window,
   from box filters of N and N^2 (the original's `mean(stdfilt(N, ones(25)), 3)`).
4. affordance = 1 - s / max(s) on valid foreground pixels, 0 elsewhere; Gaussian blur
   with sigma = 7 px; then 0 again where not valid, so the map is 0 wherever there is
   no 3-D point to suck on.

Proposals are local maxima of the affordance (dilation peak test plus greedy distance
suppression), typed suction-down when the world normal is within 40 degrees of +z
(the cup approaches from above), suction-side otherwise.

`heightmap_suction` runs the same baseline on a fused heightmap, whose filled
missing-depth cells give objects without depth (transparent, black) suction points
that no camera view can give them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from perception.errors import PerceptionInputError
from perception.geometry import normalized_rays, validate_bounds, validate_mask, validate_view
from perception.heightmap import foreground_mask
from perception.normals import normals_from_planes
from perception.types import SUCTION_DOWN, SUCTION_SIDE, Bounds, CameraView, Heightmap, SuctionProposal

#: Window of the normal-variance filter (pixels), as the original.
VARIANCE_WINDOW = 25
#: Gaussian smoothing of the affordance map (pixels), as the published visualisation.
SMOOTH_SIGMA = 7.0
#: Maximum angle between the world normal and +z for a suction-down approach.
DOWN_ANGLE = math.radians(40.0)
#: Heightmap suction: variance window and blur in cells. At 2 mm, 15 cells = 3 cm and
#: sigma 4 = 0.8 cm: the footprint of the camera-view defaults (25 px, 7 px at
#: 0.9-1.3 mm per pixel on the ARC bin floor: 2.3-3.2 cm and 0.7-0.9 cm).
HEIGHTMAP_WINDOW = 15
HEIGHTMAP_SIGMA = 4.0
#: `SuctionProposal.view` of proposals made on a heightmap rather than a camera view.
HEIGHTMAP_VIEW = -1


@dataclass
class SuctionMap:
    """Dense suction evidence for one camera view, pixel-aligned with its images."""

    affordance: np.ndarray  # (H, W) float32 in [0, 1]; 0 where not `valid`
    normals_world: np.ndarray  # (H, W, 3) unit normals towards the camera, world frame; NaN = unknown
    points_world: np.ndarray  # (H, W, 3) world points; NaN where depth is missing
    valid: np.ndarray  # (H, W) bool: foreground, depth and a normal


def suction_affordance(
    view: CameraView,
    background: CameraView | None = None,
    foreground: np.ndarray | None = None,
    *,
    window: int = VARIANCE_WINDOW,
    sigma: float = SMOOTH_SIGMA,
) -> SuctionMap:
    """Dense suction affordance of one view (the ARC normal-variance baseline).

    Foreground: `foreground` if given, else `foreground_mask(view, background)` if a
    background is given, else every pixel with depth (no background subtraction).
    `window` is the variance window (25 px), `sigma` the final Gaussian blur (7 px,
    0 = none). World points and normals use `view.cam_to_world` as given: correct a
    miscalibrated camera first with `perception.floor.corrected_view`.
    """
    _check_window(window, sigma)
    geometry, normals_cam = _geometry(view, background, foreground)
    # Local spread of the normal map (0 outside the valid foreground, as the original).
    aff = _variance_affordance(normals_cam, geometry.valid, int(window), float(sigma))
    return replace(geometry, affordance=aff)


def suction_geometry(view: CameraView, background: CameraView | None = None,
                     foreground: np.ndarray | None = None) -> SuctionMap:
    """What a suction map holds besides its scores: world points, normals and the valid
    pixels (foreground, as `suction_affordance` takes it, with depth and a normal); the
    affordance is all zero. For a method that scores the pixels itself (a trained FCN,
    `perception.affordance_model`) without computing the baseline's."""
    return _geometry(view, background, foreground)[0]


def _geometry(view: CameraView, background: CameraView | None, foreground: np.ndarray | None
              ) -> tuple[SuctionMap, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The map with a zero affordance, and the camera-frame normal planes (nx, ny, nz)."""
    view = validate_view(view, "view")
    shape = view.depth.shape
    if foreground is not None:
        fg = validate_mask(foreground, shape, "foreground")
    elif background is not None:
        fg = foreground_mask(view, background)
    else:
        fg = np.ones(shape, bool)

    d = view.depth
    has_depth = d > 0
    xn, yn = normalized_rays(view.K, shape)
    x, y = d * xn, d * yn  # 0 where depth is 0: the planar routines take zeros + a mask
    nx, ny, nz, has_normal = normals_from_planes(x, y, d, has_depth)
    valid = fg & has_normal

    R = view.cam_to_world[:3, :3]
    t = view.cam_to_world[:3, 3]
    points_world = _rotate_planes(R, (x, y, d), t)
    points_world[~has_depth] = np.nan
    normals_world = _rotate_planes(R, (nx, ny, nz))
    normals_world[~has_normal] = np.nan
    return (SuctionMap(affordance=np.zeros(shape, np.float32), normals_world=normals_world,
                       points_world=points_world, valid=valid), (nx, ny, nz))


def _variance_affordance(normals: tuple[np.ndarray, np.ndarray, np.ndarray], valid: np.ndarray, window: int,
                         sigma: float) -> np.ndarray:
    """Steps 2-4 of the baseline: 1 - normalised local spread of the normal map, blurred."""
    shape = valid.shape
    vf = valid.astype(np.float32)
    k = (int(window), int(window))
    s = np.zeros(shape, np.float32)
    for n in normals:
        n = n * vf
        mean = cv2.boxFilter(n, -1, k, borderType=cv2.BORDER_REFLECT)
        var = cv2.boxFilter(n * n, -1, k, borderType=cv2.BORDER_REFLECT)
        var -= mean * mean
        np.maximum(var, 0.0, out=var)  # float cancellation can dip below 0
        s += np.sqrt(var)
    s *= np.float32(1.0 / 3.0)
    s_max = float(s.max())
    aff = (1.0 - s * np.float32(1.0 / s_max)) if s_max > 1e-12 else np.ones(shape, np.float32)
    aff *= vf
    if sigma > 0:
        ksize = 2 * int(math.ceil(3.0 * sigma)) + 1  # +-3 sigma: the tail beyond adds < 0.3%
        aff = cv2.GaussianBlur(aff, (ksize, ksize), float(sigma), borderType=cv2.BORDER_REPLICATE)
        aff *= vf
    np.clip(aff, 0.0, 1.0, out=aff)
    return aff


def _check_window(window: int, sigma: float) -> None:
    if isinstance(window, bool) or int(window) != window or window < 3 or window % 2 == 0:
        raise PerceptionInputError(f"window: expected an odd integer >= 3, got {window}")
    if not (np.isfinite(sigma) and sigma >= 0):
        raise PerceptionInputError(f"sigma: expected a non-negative blur in pixels, got {sigma}")


def heightmap_suction(
    heightmap: Heightmap,
    *,
    window: int = HEIGHTMAP_WINDOW,
    sigma: float = HEIGHTMAP_SIGMA,
    smooth_cells: int = 5,
    baseline_cells: int = 2,
) -> SuctionMap:
    """The suction baseline on a fused heightmap instead of a camera view.

    Objects are the heightmap's `foreground | filled` cells, so objects without depth
    (transparent, black: filled at 3 cm by `fuse_heightmap`) get suction points too,
    which no camera view can give them. Normals: the object heights are box-averaged
    over object cells (`smooth_cells`), differenced over +-`baseline_cells` cells,
    n = (-dh/dx, -dh/dy, 1) / |.|, world frame, pointing up; unknown where a tangent
    neighbour is not an object cell. Then the same normal-variance affordance as
    `suction_affordance`, with `window` and `sigma` in cells (defaults 15 and 4 at
    2 mm: the footprint of the camera defaults). The map is pixel-aligned with the
    heightmap: `suction_proposals(smap, view_index=HEIGHTMAP_VIEW)` gives proposals
    whose `pixel` is the (col, row) heightmap cell and `position` the cell centre at
    its height.
    """
    if not isinstance(heightmap, Heightmap):
        raise PerceptionInputError(f"heightmap: expected a Heightmap, got {type(heightmap).__name__}")
    _check_window(window, sigma)
    for name, v in (("smooth_cells", smooth_cells), ("baseline_cells", baseline_cells)):
        if isinstance(v, bool) or int(v) != v or v < 1:
            raise PerceptionInputError(f"{name}: expected a positive integer, got {v}")
    h = heightmap.height
    if not isinstance(h, np.ndarray) or h.ndim != 2 or not np.isfinite(h).all():
        raise PerceptionInputError("heightmap.height: expected a finite (R, C) array of metres")
    shape = h.shape
    obj = validate_mask(heightmap.foreground, shape, "heightmap.foreground") | validate_mask(
        heightmap.filled, shape, "heightmap.filled")
    h = h.astype(np.float32)
    of = obj.astype(np.float32)
    k = (int(smooth_cells), int(smooth_cells))
    cnt = np.maximum(cv2.boxFilter(of, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT), 1.0)
    hs = cv2.boxFilter(h * of, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT) / cnt
    b = int(baseline_cells)
    res = float(heightmap.resolution)
    gx = np.zeros(shape, np.float32)
    gy = np.zeros(shape, np.float32)
    has_normal = np.zeros(shape, bool)
    if shape[0] > 2 * b and shape[1] > 2 * b:
        inner = (slice(b, -b), slice(b, -b))
        gx[inner] = (hs[b:-b, 2 * b:] - hs[b:-b, : -2 * b]) / np.float32(2 * b * res)
        gy[inner] = (hs[2 * b:, b:-b] - hs[: -2 * b, b:-b]) / np.float32(2 * b * res)
        has_normal[inner] = (obj[inner] & obj[b:-b, 2 * b:] & obj[b:-b, : -2 * b] & obj[2 * b:, b:-b]
                             & obj[: -2 * b, b:-b])
    inv = 1.0 / np.sqrt(gx * gx + gy * gy + 1.0)
    nx, ny, nz = -gx * inv, -gy * inv, inv
    valid = obj & has_normal
    aff = _variance_affordance((nx, ny, nz), valid, int(window), float(sigma))

    rows, cols = shape
    xs = heightmap.bounds.x[0] + (np.arange(cols, dtype=np.float32) + 0.5) * np.float32(res)
    ys = heightmap.bounds.y[0] + (np.arange(rows, dtype=np.float32) + 0.5) * np.float32(res)
    points = np.empty(shape + (3,), np.float32)
    points[..., 0] = xs[None, :]
    points[..., 1] = ys[:, None]
    points[..., 2] = np.float32(heightmap.bounds.z[0]) + h
    points[~obj] = np.nan
    normals = np.stack([nx, ny, nz], axis=-1).astype(np.float32)
    normals[~has_normal] = np.nan
    return SuctionMap(affordance=aff, normals_world=normals, points_world=points, valid=valid)


def _rotate_planes(R: np.ndarray, planes: tuple[np.ndarray, ...], t: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) float32 of R @ (x, y, z) (+ t), computed plane by plane."""
    h, w = planes[0].shape
    out = np.empty((h, w, 3), np.float32)
    for i in range(3):
        acc = planes[0] * np.float32(R[i, 0])
        acc += planes[1] * np.float32(R[i, 1])
        acc += planes[2] * np.float32(R[i, 2])
        if t is not None:
            acc += np.float32(t[i])
        out[..., i] = acc
    return out


def _peaks(aff: np.ndarray, radius: int, min_score: float) -> np.ndarray:
    """Flat indices of pixels equal to the maximum of their (2r+1)^2 neighbourhood."""
    # A square window: OpenCV runs it as two separable 1-D passes; the greedy pass in
    # suction_proposals then enforces the Euclidean distance.
    kernel = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    local_max = cv2.dilate(aff, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0.0)
    return np.flatnonzero((aff >= local_max) & (aff > min_score))


def suction_proposals(
    smap: SuctionMap,
    max_proposals: int = 20,
    min_distance_px: int = 20,
    bounds: Bounds | None = None,
    view_index: int = 0,
    *,
    min_score: float = 0.0,
    down_angle: float = DOWN_ANGLE,
    peaks_only: bool = True,
) -> list[SuctionProposal]:
    """Up to `max_proposals` suction points, best first, at least `min_distance_px` apart.

    Candidates are pixels that equal the grey dilation of the affordance over a disc of
    half-width `min_distance_px` (the peak test) with score > `min_score` and a valid point
    and normal, optionally inside `bounds` (x, y and z, inclusive). Plateaus give several
    equal peaks, so a greedy pass then keeps the best and drops any candidate within
    `min_distance_px` of a kept one. Primitive: suction-down when the angle between the
    world normal and +z is <= `down_angle` (40 degrees), else suction-side.

    `peaks_only=False` drops the peak test: every valid pixel is a candidate and the
    greedy spacing pass alone spreads them out. A smoothed map has about one peak per
    object; a planner that suppresses failed spots needs the next-best points on the
    same surface, as the paper's dense maps give them.
    """
    if not isinstance(smap, SuctionMap):
        raise PerceptionInputError(f"smap: expected a SuctionMap, got {type(smap).__name__}")
    if int(max_proposals) != max_proposals or max_proposals < 0:
        raise PerceptionInputError(f"max_proposals: expected a non-negative integer, got {max_proposals}")
    if int(min_distance_px) != min_distance_px or min_distance_px < 1:
        raise PerceptionInputError(f"min_distance_px: expected a positive integer, got {min_distance_px}")
    aff = smap.affordance
    if aff.ndim != 2 or aff.dtype != np.float32:
        raise PerceptionInputError(f"smap.affordance: expected (H, W) float32, got {aff.shape} {aff.dtype}")
    if bounds is not None:
        bounds = validate_bounds(bounds)
    if max_proposals == 0:
        return []

    h, w = aff.shape
    if peaks_only:
        cand = _peaks(aff, int(min_distance_px), float(min_score))
    else:
        cand = np.flatnonzero(aff.ravel() > float(min_score))
    cand = cand[smap.valid.ravel()[cand]]
    pts = smap.points_world.reshape(-1, 3)[cand]
    nrm = smap.normals_world.reshape(-1, 3)[cand]
    ok = np.isfinite(pts).all(axis=1) & np.isfinite(nrm).all(axis=1)
    if bounds is not None:
        b = bounds.as_array()
        ok &= ((pts >= b[:, 0]) & (pts <= b[:, 1])).all(axis=1)
    cand, pts, nrm = cand[ok], pts[ok], nrm[ok]
    scores = aff.ravel()[cand]
    order = np.lexsort((cand, -scores))  # score descending, then pixel order: deterministic
    cand, pts, nrm, scores = cand[order], pts[order], nrm[order], scores[order]
    v, u = cand // w, cand % w

    keep: list[int] = []
    alive = np.ones(cand.size, bool)
    r2 = float(min_distance_px) ** 2
    cos_down = math.cos(down_angle)
    while len(keep) < max_proposals and alive.any():  # at most max_proposals rounds
        i = int(np.argmax(alive))  # best remaining candidate
        keep.append(i)
        alive &= (u - u[i]) ** 2 + (v - v[i]) ** 2 >= r2
    out = []
    for i in keep:
        n = nrm[i].astype(np.float64)
        n /= np.linalg.norm(n)
        primitive = SUCTION_DOWN if n[2] >= cos_down else SUCTION_SIDE
        out.append(
            SuctionProposal(
                position=pts[i].astype(np.float64),
                normal=n,
                primitive=primitive,
                score=float(np.clip(scores[i], 0.0, 1.0)),
                pixel=(int(u[i]), int(v[i])),
                view=int(view_index),
            )
        )
    return out
