"""Register the bin cameras to each other on the empty bin: floor and walls.

Why: per-camera floor levelling (`perception.floor`) fixes each camera's height and
tilt, but not its x-y error. In the ARC 2017 two-view sample the cameras, each levelled
on its own floor, still disagree by about 3 cm in x and 1 cm in y, so max-fusion puts a
second copy of the flashlight, the scissors and the whisk into the heightmap a few
centimetres from the first, and a grasp planned on the ghost closes on nothing. The
empty bin holds what is needed to fix that: its floor fixes height and tilt, its walls
fix x, y and the turn about the vertical.

Method (`register_bin_cameras`), on the empty-bin captures only:

1. Level each camera on its own floor (`floor.floor_correction`): the starting guess.
2. Cloud of each levelled background: every `stride`-th pixel inside the bounds grown
   by `margin` in x-y (floor and walls), from 3 cm under the floor to the top of the
   bounds; normals from the organised image (`normals.estimate_normals`).
3. Align every other camera to the first (the reference) by trimmed symmetric
   point-to-plane ICP in all six degrees of freedom, turns about the bin's bottom
   centre: exact nearest neighbours (FLANN's single k-d tree: deterministic) within 2 cm
   and seen from the same side, the linearised least-squares step, until the step is
   under 0.02 mm and 0.002 degrees; then the reverse alignment, which must agree.
4. Keep the cameras' mean in x, y and turn (the reference is not known to be better
   than the others, so no camera's calibration is preferred), then level the mean of
   the registered cameras' floor planes once (`floor._correction_from_plane`).

A registration that cannot be trusted (too little overlap; a pose parameter the matched
surfaces leave loose, as a floor without walls leaves x, y and the turn; a median
residual over 1 cm; a correction over 10 cm or 10 degrees; the two directions
disagreeing by more than 5 mm or 1 degree) is
refused with its reason (`Registration.failure`); the fusion then falls back to each
camera levelled on its own floor (heights right, x-y as calibrated) and says so once in
the log. (The authors' rule, the poses as given, is no better in x-y and is off in
height by each camera's floor error: 4.5 cm and 3.7 cm on the ARC sample.)
Results are memoised on exactly the data they read (the sampled depth, a checksum of
the rest).
"""
from __future__ import annotations

import logging
import math
import threading
import zlib
from collections import OrderedDict
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from perception.floor import _correction_from_plane, _fit_floor_plane, _with_pose, floor_correction
from perception.geometry import backproject, validate_bounds, validate_view
from perception.normals import estimate_normals
from perception.types import Bounds, CameraView

log = logging.getLogger(__name__)

#: Sampling stride (pixels) of the background clouds.
STRIDE = 4
#: Metres beyond the x-y bounds that still count as bin (the walls).
MARGIN = 0.08
#: Correspondence distance (m): pairs further apart are not the same surface.
TRIM = 0.02
MAX_ITERATIONS = 40
#: Largest disagreement between aligning camera i to the reference and the reverse.
MAX_DISAGREEMENT_M, MAX_DISAGREEMENT_DEG = 0.005, 1.0
#: Acceptance limits.
MIN_INLIERS = 500
#: Nominal depth noise per point (m), and the largest standard error of a pose
#: parameter that the matched surfaces may leave at that noise.
NOISE = 0.003
MAX_STD_ERROR_M, MAX_STD_ERROR_DEG = 0.002, 0.2
MAX_RESIDUAL = 0.01
MAX_TRANSLATION = 0.10
MAX_ROTATION_DEG = 10.0


@dataclass(frozen=True)
class Registration:
    """Per-camera pose corrections (left-multiply cam_to_world), or why there are none.

    When `failure` is set, `corrections[i]` is camera i's own floor levelling
    (`floor.floor_correction`, None where it finds no floor); `residuals[i]` is camera i's median point-to-plane distance to the
    reference after alignment (0 for the reference), `inliers[i]` its matched points.
    """

    corrections: tuple[np.ndarray | None, ...]
    residuals: tuple[float, ...]
    inliers: tuple[int, ...]
    failure: str | None = None

    @property
    def ok(self) -> bool:
        return self.failure is None


def register_bin_cameras(backgrounds: Sequence[CameraView], bounds: Bounds) -> Registration:
    """Register the cameras whose empty-bin captures are `backgrounds` (see the module doc)."""
    bounds = validate_bounds(bounds)
    bgs = [validate_view(bg, f"backgrounds[{i}]") for i, bg in enumerate(backgrounds)]
    return _cached_registration(bgs, bounds)


def registered_views(views: Sequence[CameraView], backgrounds: Sequence[CameraView],
                     bounds: Bounds) -> tuple[list[CameraView], list[CameraView], Registration]:
    """The views and backgrounds with their poses corrected by `register_bin_cameras`."""
    reg = register_bin_cameras(backgrounds, bounds)
    fixed = [_with_pose(validate_view(v, f"views[{i}]"), c) for i, (v, c) in enumerate(zip(views, reg.corrections))]
    fixed_bgs = [_with_pose(validate_view(b, f"backgrounds[{i}]"), c)
                 for i, (b, c) in enumerate(zip(backgrounds, reg.corrections))]
    return fixed, fixed_bgs, reg


# ---------------------------------------------------------------------------- memo

_CACHE_SIZE = 16
_cache: OrderedDict = OrderedDict()
_lock = threading.Lock()
_warned: set = set()


def _key(bgs: Sequence[CameraView], bounds: Bounds) -> tuple:
    """Everything the registration reads: each background's depth on the sampling grid
    (exact) and a checksum of the whole image (the normals look at neighbours off the
    grid), its K and pose; and the bounds."""
    parts = []
    for bg in bgs:
        depth = np.ascontiguousarray(bg.depth)
        parts += [depth[::STRIDE, ::STRIDE].tobytes(), depth.shape, zlib.adler32(depth.data),
                  np.asarray(bg.K, np.float64).tobytes(), np.asarray(bg.cam_to_world, np.float64).tobytes()]
    return (tuple(parts), bounds.x, bounds.y, bounds.z)


def _cached_registration(bgs: Sequence[CameraView], bounds: Bounds) -> Registration:
    """register_bin_cameras on validated inputs, memoised on the bytes it reads."""
    key = _key(bgs, bounds)
    with _lock:
        if key in _cache:
            _cache.move_to_end(key)
            return _cache[key]
    reg = _register(bgs, bounds)
    with _lock:
        _cache[key] = reg
        while len(_cache) > _CACHE_SIZE:
            _cache.popitem(last=False)
        if reg.failure is not None and hash(key) not in _warned:
            if len(_warned) > 1000:  # a cell whose backgrounds change for ever: warn again rather than grow
                _warned.clear()
            _warned.add(hash(key))
            log.warning("bin cameras not registered (%s): each camera levelled on its own floor, x-y as calibrated",
                        reg.failure)
    return reg


# -------------------------------------------------------------------------- method

def _register(bgs: Sequence[CameraView], bounds: Bounds) -> Registration:
    n = len(bgs)
    levels = [floor_correction(bg, bounds) for bg in bgs]
    fail = Registration(tuple(levels), (0.0,) * n, (0,) * n, None)
    if any(c is None for c in levels):
        missing = [i for i, c in enumerate(levels) if c is None]
        return _failed(fail, f"no floor found in the empty-bin capture of camera(s) {missing}")
    clouds = [_cloud(_with_pose(bg, c), bounds) for bg, c in zip(bgs, levels)]
    centre = np.array([(bounds.x[0] + bounds.x[1]) / 2.0, (bounds.y[0] + bounds.y[1]) / 2.0, bounds.z[0]])
    aligned = [np.eye(4)]
    residuals, inliers = [0.0], [len(clouds[0][0])]
    for i in range(1, n):
        forward, res, count, why = _icp(*clouds[i], *clouds[0], centre)
        if why is None:
            backward, _, _, why = _icp(*clouds[0], *clouds[i], centre)
        if why is not None:
            return _failed(fail, f"camera {i} against camera 0: {why}")
        angle, shift = _size(backward @ forward, centre)
        if shift > MAX_DISAGREEMENT_M or angle > MAX_DISAGREEMENT_DEG:
            return _failed(fail, (f"camera {i} against camera 0: aligning either way disagrees by "
                                  f"{shift * 1000:.1f} mm and {angle:.2f} degrees (the bin does not fix the pose)"))
        aligned.append(_halfway(forward, np.linalg.inv(backward)))
        residuals.append(res)
        inliers.append(count)
    mean_inv = np.linalg.inv(_mean_planar_motion(aligned, centre))
    moved = [mean_inv @ T @ c for T, c in zip(aligned, levels)]
    floor = _mean_floor_plane([_with_pose(bg, m) for bg, m in zip(bgs, moved)], bounds)
    if floor is None:
        return _failed(fail, "no floor found in the registered clouds")
    level = _correction_from_plane(floor, bounds)
    corrections = tuple(level @ m for m in moved)
    return Registration(corrections, tuple(residuals), tuple(inliers), None)


def _failed(template: Registration, why: str) -> Registration:
    return Registration(template.corrections, template.residuals, template.inliers, why)


def _cloud(bg: CameraView, bounds: Bounds) -> tuple[np.ndarray, np.ndarray]:
    """World points and unit normals of the empty bin (floor and walls), float64."""
    cam = backproject(bg.depth, bg.K)
    normals = estimate_normals(cam)[::STRIDE, ::STRIDE].reshape(-1, 3)
    cam = cam[::STRIDE, ::STRIDE].reshape(-1, 3).astype(np.float64)
    R, t = bg.cam_to_world[:3, :3], bg.cam_to_world[:3, 3]
    ok = np.isfinite(cam).all(axis=1) & np.isfinite(normals).all(axis=1)
    pts = cam[ok] @ R.T + t
    nrm = normals[ok].astype(np.float64) @ R.T
    inside = ((pts[:, 0] > bounds.x[0] - MARGIN) & (pts[:, 0] < bounds.x[1] + MARGIN)
              & (pts[:, 1] > bounds.y[0] - MARGIN) & (pts[:, 1] < bounds.y[1] + MARGIN)
              & (pts[:, 2] > bounds.z[0] - 0.03) & (pts[:, 2] < bounds.z[1]))
    return pts[inside], nrm[inside]


def _icp(src: np.ndarray, src_normals: np.ndarray, dst: np.ndarray, dst_normals: np.ndarray,
         centre: np.ndarray) -> tuple[np.ndarray, float, int, str | None]:
    """Rigid T (4x4) moving src onto dst; its median residual, inliers, or why not.

    Symmetric point-to-plane: each pair's residual is measured along the mean of its two
    normals. Plain point-to-plane on the ARC bin depends on which camera is the source
    (x is held only by the few wall points both cameras see, and one camera's normals
    there decide it: 3.5 degrees and 4 cm apart); the symmetric form gives the same
    answer both ways within 3 mm, which `_register` checks. Each step's geometry is
    checked first (`_loose`).
    """
    if len(src) < MIN_INLIERS or len(dst) < MIN_INLIERS:
        return np.eye(4), math.inf, 0, f"too few bin points ({len(src)} and {len(dst)}, need {MIN_INLIERS})"
    # FLANN's single k-d tree (algorithm 4): exact and deterministic (the randomised
    # forest, algorithm 1, gave another registration in every process).
    index = cv2.flann_Index(dst.astype(np.float32), dict(algorithm=4, leaf_max_size=10))
    T = np.eye(4)
    res, count = math.inf, 0
    for it in range(MAX_ITERATIONS):
        moved = src @ T[:3, :3].T + T[:3, 3]
        idx, d2 = index.knnSearch(moved.astype(np.float32), 1, params=dict())
        j = idx[:, 0]
        # A surface both cameras see, they see from the same side (the normals face the
        # viewer): a wall's inner face is not matched with its outer face.
        same_side = np.einsum("ij,ij->i", src_normals @ T[:3, :3].T, dst_normals[j]) > 0.5
        ok = (np.sqrt(d2[:, 0]) < TRIM) & same_side
        count = int(ok.sum())
        if count < MIN_INLIERS:
            return T, math.inf, count, f"too little overlap ({count} matched points, need {MIN_INLIERS})"
        j = j[ok]
        p, q = moved[ok] - centre, dst[j] - centre
        n = src_normals[ok] @ T[:3, :3].T + dst_normals[j]
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        A = np.hstack([np.cross(p, n), n])
        b = np.einsum("ij,ij->i", q - p, n)
        loose = _loose(A)
        if loose:
            return T, math.inf, count, "the matched bin surfaces leave the pose loose: " + ", ".join(loose)
        step = np.linalg.solve(A.T @ A, A.T @ b)
        T = _about(_small_motion(step), centre) @ T
        res = float(np.median(np.abs(b - A @ step)))
        if np.linalg.norm(step[3:]) < 2e-5 and np.degrees(np.linalg.norm(step[:3])) < 2e-3:
            break
    angle, shift = _size(T, centre)
    if res > MAX_RESIDUAL:
        return T, res, count, f"median residual {res * 1000:.1f} mm > {MAX_RESIDUAL * 1000:.0f} mm"
    if shift > MAX_TRANSLATION or angle > MAX_ROTATION_DEG:
        return T, res, count, (f"correction of {shift * 100:.1f} cm and {angle:.1f} degrees is more than "
                               f"{MAX_TRANSLATION * 100:.0f} cm / {MAX_ROTATION_DEG:.0f} degrees")
    return T, res, count, None


def _loose(A: np.ndarray) -> list[str]:
    """The pose parameters that the matched surfaces do not fix (empty when all are fixed).

    The standard error of each parameter of the least-squares step, for a nominal
    `NOISE` per point: a bin seen only through its floor leaves x, y and the turn about
    z free, which no residual would show.
    """
    H = A.T @ A
    if np.linalg.cond(H) > 1e12:
        var = np.full(6, np.inf)
    else:
        var = np.diag(np.linalg.inv(H)) * NOISE * NOISE
    err = np.sqrt(np.maximum(var, 0.0))
    loose = [f"{name} +-{e * 1000:.1f} mm" for name, e in zip("xyz", err[3:]) if e > MAX_STD_ERROR_M]
    loose += [f"turn about {name} +-{math.degrees(e):.2f} degrees" for name, e in zip("xyz", err[:3])
              if math.degrees(e) > MAX_STD_ERROR_DEG]
    return loose


def _size(T: np.ndarray, centre: np.ndarray) -> tuple[float, float]:
    """(degrees turned, metres the centre moves) of the rigid motion T."""
    angle = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(T[:3, :3]) - 1.0) / 2.0))))
    return angle, float(np.linalg.norm(T[:3, 3] + T[:3, :3] @ centre - centre))


def _halfway(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rigid motion half-way between two close ones (a @ half of a^-1 b)."""
    d = np.linalg.inv(a) @ b
    rvec = cv2.Rodrigues(d[:3, :3])[0].ravel()
    half = np.eye(4)
    half[:3, :3] = cv2.Rodrigues(rvec / 2.0)[0]
    half[:3, 3] = d[:3, 3] / 2.0  # exact enough for the sub-degree differences accepted
    return a @ half


def _small_motion(step: np.ndarray) -> np.ndarray:
    """The rigid motion of the linearised step (rx, ry, rz, tx, ty, tz)."""
    M = np.eye(4)
    M[:3, :3] = cv2.Rodrigues(np.asarray(step[:3], np.float64).reshape(3, 1))[0]
    M[:3, 3] = step[3:]
    return M


def _about(M: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """M expressed about `centre` instead of the origin."""
    shift, back = np.eye(4), np.eye(4)
    shift[:3, 3], back[:3, 3] = -centre, centre
    return back @ M @ shift


def _mean_planar_motion(motions: Sequence[np.ndarray], centre: np.ndarray) -> np.ndarray:
    """Mean x-y shift and turn about the vertical (about `centre`) of the motions."""
    yaw = float(np.mean([math.atan2(M[1, 0], M[0, 0]) for M in motions]))
    shift = np.mean([M[:3, 3] + M[:3, :3] @ centre - centre for M in motions], axis=0)
    P = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    P[:2, :2] = [[c, -s], [s, c]]
    P[:2, 3] = shift[:2]
    return _about(P, centre)


def _mean_floor_plane(bgs: Sequence[CameraView], bounds: Bounds) -> np.ndarray | None:
    """The mean of the registered cameras' floor planes (each camera the same weight), or
    None when one of them finds no floor."""
    planes = [_fit_floor_plane(bg, bounds, 0.6, 8) for bg in bgs]
    if any(p is None for p in planes):
        return None
    return np.mean(np.stack(planes), axis=0)
