"""Seal quality: re-score suction proposals by whether a cup would really seal there.

The normal-variance baseline (`perception.suction`) says where a surface is locally
smooth. A suction pick still fails when (1) something else is hit first: a taller
neighbour, a bin wall, the rim of a cavity or the object's own slope stands in the tool's
path, so the cup stops before its centre reaches the intended surface; (2) the lip leaks:
part of the ring the lip rests on lies over the object's edge, on a neighbour, on a step
or on a surface too curved for the cup; (3) the seal peels: the object's weight acts far
from the cup (torque). Each is visible in depth alone, as a real cell sees it, so this
module checks them per proposal from the view's points, with no ground truth:

* **lip** (`_lip_check`): the proposal's tangent plane is sampled at the spot, on a small
  centre ring and on the lip ring (radius `cup_radius`, and `ring_margin` beyond); each
  sample is projected into the view and replaced by the point seen there, which must lie
  on the spot's own segment. A plane is fitted to the lip ring (a bellows lip seals on a
  dome or a cylinder if its rim lies in a plane). An angle of the ring is supported when
  its points lie within `max_deviation` of that plane: over an edge the view sees the
  floor or a lower object, on a step a point off the plane, in a hole nothing.
  `min_coverage` of the angles must be supported; the spot may lie at most `max_valley`
  below the plane; the plane's normal must agree within `max_angle` with the proposal's
  normal and with the centre ring's plane (a ridge or corner under the centre). With
  `refine_normal` the returned proposal approaches square to the lip's plane.
* **corridor** (`_corridor_blocking`): the cylinder of `tool_radius` along the approach
  axis for `corridor_length` (the tool) projects into a rectangle of pixels; a fixed grid
  over it is looked up, in this view and in `context_views` (the bin's other cameras).
  A seen point inside the cylinder more than `rise_tolerance` above the spot blocks it.
* **hull and pit**: own-segment points within `hull_radius` of the axis standing more
  than `hull_rise` above the spot put it under its object's convex hull (a dent, a
  valley), and surroundings higher than `pit_depth` in `pit_fraction` of the directions
  within `pit_radius` wall it in (the inside of a mug, a narrow well between tall
  objects): the tool meets the rim first.
* **torque**: the mask is split into segments at depth discontinuities (`jump`, half
  resolution, connected components); the horizontal distance from the spot to its
  segment's centroid (where the weight acts, seen from above) scores it down smoothly.

Quality = (1 - 0.5 dev / max_deviation) (1 - 0.5 angle / max_angle) (torque factor)
(tilt factor: a horizontal approach costs `tilt_weight`); the new score is quality x
(1 - affordance_weight + affordance_weight x old score). A proposal failing a hard check
is dropped (or, with `keep_rejected`, ranked after every accepted one at
`rejected_scale` x its score). `seal_checks` returns the findings for traces and tuning.

Vectorised over the proposals: fixed sample layouts, one gather per layout, batched 3 x 3
eigen-decompositions; the per-pixel work is the half-resolution segmentation. Defaults
were tuned against the physics of `sim.suction_model` with `bench/suction_pick_rate.py`
(seeds 100-104). See docs/perception.md, "Seal quality".
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from perception.errors import PerceptionInputError
from perception.geometry import validate_mask, validate_view
from perception.suction import DOWN_ANGLE
from perception.types import SUCTION_DOWN, SUCTION_SIDE, CameraView, SuctionProposal

#: Lip radius of the cell's cup (a 24 mm bellows cup), metres.
CUP_RADIUS = 0.012


@dataclass(frozen=True)
class SealSettings:
    """The checks' thresholds; `seal_quality` takes each as a keyword argument."""

    # the lip
    cup_radius: float = CUP_RADIUS  # lip radius, metres
    ring_margin: float = 0.0  # the lip must also rest on the surface this far outside its radius, metres
    ring_samples: int = 24  # angles sampled around the lip ring
    min_coverage: float = 0.95  # fraction of those angles where the lip must be supported
    max_deviation: float = 0.004  # how far a supported lip point may be off the fitted plane, metres
    max_valley: float = 0.006  # how far the spot may lie below the lip's plane (the cup's reach), metres
    max_angle: float = math.radians(12.0)  # lip plane's normal vs the proposal's and the centre ring's
    centre_radius: float = 0.004  # radius of the centre ring, metres
    visibility_tolerance: float = 0.004  # the spot must be the surface seen at its pixel, metres
    # the tool's path
    tool_radius: float = 0.016  # radius of the approach corridor, metres
    corridor_length: float = 0.34  # its length above the spot (the tool's), metres
    rise_tolerance: float = 0.006  # how far a corridor point may stand above the spot, metres
    min_blocking_points: int = 2  # points it takes to block (a noise guard; also for the hull test)
    hull_radius: float = 0.05  # own-segment points this close to the axis may not stand...
    hull_rise: float = 0.01  # ...more than this above the spot (it would be under its hull), metres
    pit_radius: float = 0.05  # within this distance of the spot, walls...
    pit_depth: float = 0.03  # ...standing this far above it...
    pit_fraction: float = 0.75  # ...in this fraction of the directions: the spot is in a pit
    # segments and scoring
    jump: float = 0.008  # depth step between neighbouring (half-resolution) pixels that separates segments, metres
    lever_scale: float = 0.05  # spot-to-centroid distance at which the torque penalty is full, metres
    torque_weight: float = 0.3  # score cost at full lever
    tilt_weight: float = 0.5  # score cost of a horizontal approach (in proportion to the tilt from vertical)
    affordance_weight: float = 0.5  # how much of the original score carries over
    refine_normal: bool = True  # approach along the lip plane's normal
    keep_rejected: bool = False  # keep failed proposals (ranked after the accepted ones) instead of dropping
    rejected_scale: float = 0.05  # score factor of kept rejected proposals


@dataclass(frozen=True)
class SealCheck:
    """What the checks found for one proposal (for traces, tests and tuning)."""

    accepted: bool
    reason: str  # "ok", "unseen", "coverage", "valley", "angle", "blocked", "concave", "pit"
    quality: float  # in [0, 1], before the affordance term
    coverage: float  # fraction of ring angles where the lip is supported
    deviation: float  # ring points' distance to the fitted plane that min_coverage of the lip stays within, metres
    valley: float  # how far the spot lies below the lip's plane, metres
    angle: float  # fitted normal vs proposal normal, radians
    blocking_points: int  # seen points inside the approach corridor above the spot (all views)
    # (blocking_points -1, hull_height and pit_height NaN: not checked, see seal_checks(lazy=True))
    hull_height: float  # how far own-segment points near the axis stand above the spot, metres (0 without a mask)
    pit_height: float  # the height the surroundings exceed in pit_fraction of the directions, metres
    lever: float  # horizontal distance spot - segment centroid, metres (0 without a mask)
    normal: np.ndarray  # (3,) approach normal used (fitted if refine_normal), world frame


def seal_quality(view: CameraView, proposals: Sequence[SuctionProposal], mask: np.ndarray | None = None,
                 *, context_views: Sequence[CameraView] = (), **settings) -> list[SuctionProposal]:
    """Re-score `proposals` by the seal checks in `view`'s depth; best first.

    `proposals` should come from `view` (their points are looked up in its depth; a
    proposal hidden in this view is rejected as unseen). `mask` is the view's object
    mask, un-eroded (e.g. `trees.perceive.object_mask`): it is segmented for the
    same-object lip test and the torque and hull terms, which are skipped without it. The
    corridor uses every pixel with depth of `view` and of each of `context_views` (the
    bin's other cameras: a wall or a neighbour one camera cannot see, another does).
    Settings: the fields of `SealSettings`, by keyword. Accepted proposals come first, by
    their new score; rejected ones are dropped unless `keep_rejected=True`.
    `refine_normal` replaces the normal by the fitted lip plane's (and the primitive
    accordingly); position, pixel and view are kept.
    """
    s = make_settings(**settings)
    r = _evaluate(view, proposals, mask, context_views, s, lazy=True)
    accepted, rejected = [], []
    cos_down = math.cos(DOWN_ANGLE)
    for i, prop in enumerate(proposals):
        if not (r["accepted"][i] or s.keep_rejected):
            continue
        base = (1.0 - s.affordance_weight) + s.affordance_weight * min(max(float(prop.score), 0.0), 1.0)
        score = float(r["quality"][i]) * base
        normal = r["normal"][i] if s.refine_normal else np.asarray(prop.normal, float)
        primitive = SUCTION_DOWN if normal[2] >= cos_down else SUCTION_SIDE
        if r["accepted"][i]:
            accepted.append(dataclasses.replace(prop, score=score, normal=normal, primitive=primitive))
        else:
            rejected.append(dataclasses.replace(prop, score=s.rejected_scale * score, normal=normal,
                                                primitive=primitive))
    accepted.sort(key=lambda q: -q.score)
    rejected.sort(key=lambda q: -q.score)
    return accepted + rejected


def make_settings(**settings) -> SealSettings:
    """`SealSettings` from keywords, each checked; unknown names are an error that names them."""
    known = {f.name for f in dataclasses.fields(SealSettings)}
    unknown = sorted(set(settings) - known)
    if unknown:
        raise PerceptionInputError(f"seal_quality: unknown setting(s) {unknown}; known: {sorted(known)}")
    s = SealSettings(**settings)
    for name in ("cup_radius", "tool_radius", "corridor_length", "max_deviation", "max_valley", "lever_scale",
                 "visibility_tolerance", "jump", "hull_radius", "hull_rise", "pit_radius", "pit_depth",
                 "centre_radius"):
        _check_positive(name, getattr(s, name))
    for name in ("ring_margin", "rise_tolerance"):
        _check_number(name, getattr(s, name), lo=0.0)
    for name in ("min_coverage", "torque_weight", "tilt_weight", "affordance_weight", "rejected_scale",
                 "pit_fraction"):
        _check_number(name, getattr(s, name), lo=0.0, hi=1.0)
    _check_number("max_angle", s.max_angle, lo=1e-6, hi=math.pi / 2)
    for name, lo in (("ring_samples", 4), ("min_blocking_points", 1)):
        v = getattr(s, name)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise PerceptionInputError(f"{name}: expected an integer >= {lo}, got {v!r}")
    for name in ("refine_normal", "keep_rejected"):
        if not isinstance(getattr(s, name), bool):
            raise PerceptionInputError(f"{name}: expected True or False, got {getattr(s, name)!r}")
    if s.tool_radius < s.cup_radius:
        raise PerceptionInputError(f"tool_radius: expected >= cup_radius ({s.cup_radius}), got {s.tool_radius}")
    return s


def seal_checks(view: CameraView, proposals: Sequence[SuctionProposal], mask: np.ndarray | None = None,
                *, context_views: Sequence[CameraView] = (), lazy: bool = False, **settings) -> list[SealCheck]:
    """The per-proposal findings behind `seal_quality`, in the order of `proposals`.

    `lazy=True` (what `seal_quality` does) skips the corridor, hull and pit checks of
    proposals already rejected by the lip or visibility checks: their `blocking_points`
    is then -1 and `hull_height`, `pit_height` NaN.
    """
    r = _evaluate(view, proposals, mask, context_views, make_settings(**settings), lazy)
    return [SealCheck(accepted=bool(r["accepted"][i]), reason=str(r["reason"][i]), quality=float(r["quality"][i]),
                      coverage=float(r["coverage"][i]), deviation=float(r["deviation"][i]),
                      valley=float(r["valley"][i]), angle=float(r["angle"][i]),
                      blocking_points=int(r["blocking"][i]), hull_height=float(r["hull"][i]),
                      pit_height=float(r["pit"][i]), lever=float(r["lever"][i]), normal=r["normal"][i])
            for i in range(len(r["accepted"]))]


def _evaluate(view: CameraView, proposals: Sequence[SuctionProposal], mask: np.ndarray | None,
              context_views: Sequence[CameraView], s: SealSettings, lazy: bool) -> dict[str, np.ndarray]:
    """Every check on every proposal, as (N,) arrays (and "normal": (N, 3) world)."""
    view = validate_view(view, "view")
    pos, nrm = _proposal_arrays(proposals)
    if mask is not None:
        mask = validate_mask(mask, view.depth.shape, "mask")
    if isinstance(context_views, CameraView) or not isinstance(context_views, Sequence):
        raise PerceptionInputError(f"context_views: expected a list of CameraView, got {type(context_views).__name__}")
    others = [_Camera(validate_view(v, f"context_views[{i}]")) for i, v in enumerate(context_views)]
    n = len(pos)
    if n == 0:
        empty = {k: np.zeros(0) for k in ("quality", "coverage", "deviation", "valley", "angle", "blocking", "hull",
                                          "pit", "lever")}
        return {**empty, "normal": np.zeros((0, 3)), "reason": np.zeros(0, object), "accepted": np.zeros(0, bool)}
    cam = _Camera(view)
    p0, n0 = cam.to_cam(pos), cam.rotate_to_cam(nrm)
    seg = _Segments(cam, view.depth, mask, s.jump) if mask is not None else None
    spot = seg.label_at(pos) if seg is not None else np.zeros(n, np.intp)
    r: dict[str, np.ndarray] = {"seen": _visible(cam, p0, s.visibility_tolerance)}
    r.update(_lip_check(cam, p0, n0, s, seg, spot))
    axis_cam = r["normal"] if s.refine_normal else n0
    axis = cam.rotate_to_world(axis_cam)
    axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)
    r["normal"] = axis
    lip_ok = (r["seen"] & (r["coverage"] >= s.min_coverage - 1e-9) & (r["valley"] <= s.max_valley)
              & (r["angle"] <= s.max_angle))
    todo = np.flatnonzero(lip_ok) if lazy else np.arange(n)
    r["blocking"] = np.full(n, -1, np.intp)
    r["hull"] = np.full(n, np.nan)
    r["pit"] = np.full(n, np.nan)
    if todo.size:
        blocking = _corridor_blocking(cam, p0[todo], axis_cam[todo], s)
        for other in others:
            blocking += _corridor_blocking(other, other.to_cam(pos[todo]), other.rotate_to_cam(axis[todo]), s)
        r["blocking"][todo] = blocking
        r["pit"][todo] = _pit_height(cam, p0[todo], axis_cam[todo], s)
        r["hull"][todo] = (seg.height_above(pos[todo], axis[todo], spot[todo], s.hull_radius, s.min_blocking_points)
                           if seg is not None else 0.0)
    r["lever"] = seg.levers(pos, spot) if seg is not None else np.zeros(n)
    r["quality"] = _quality(r, s)
    r["reason"] = _reasons(r, s)
    r["accepted"] = r["reason"] == "ok"
    return r


def _quality(r: dict[str, np.ndarray], s: SealSettings) -> np.ndarray:
    """(N,) in [0, 1]: lip flatness x normal agreement (as the shape of a vacuum-quality rule),
    x torque (distance to the segment's centroid) x tilt of the approach from vertical."""
    tilt = np.arccos(np.clip(r["normal"][:, 2], -1.0, 1.0))
    return ((1.0 - 0.5 * np.clip(r["deviation"] / s.max_deviation, 0.0, 1.0))
            * (1.0 - 0.5 * np.clip(r["angle"] / s.max_angle, 0.0, 1.0))
            * (1.0 - s.torque_weight * np.minimum(1.0, (r["lever"] / s.lever_scale) ** 2))
            * (1.0 - s.tilt_weight * np.minimum(1.0, tilt / (0.5 * np.pi))))


def _reasons(r: dict[str, np.ndarray], s: SealSettings) -> np.ndarray:
    """(N,) "ok" or the most basic failed check (later entries overwrite earlier ones)."""
    reasons = np.full(len(r["seen"]), "ok", dtype=object)
    with np.errstate(invalid="ignore"):  # NaN (not checked) compares False
        for failed, why in ((r["pit"] > s.pit_depth, "pit"), (r["hull"] > s.hull_rise, "concave"),
                            (r["blocking"] >= s.min_blocking_points, "blocked"), (r["angle"] > s.max_angle, "angle"),
                            (r["valley"] > s.max_valley, "valley"),
                            (r["coverage"] < s.min_coverage - 1e-9, "coverage"), (~r["seen"], "unseen")):
            reasons[failed] = why
    return reasons


# ----------------------------------------------------------------------- inputs


def _check_number(name: str, v: object, lo: float | None = None, hi: float | None = None) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
        raise PerceptionInputError(f"{name}: expected a finite number, got {v!r}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise PerceptionInputError(f"{name}: expected a number in [{lo}, {hi}], got {v!r}")


def _check_positive(name: str, v: object) -> None:
    _check_number(name, v)
    if not v > 0:  # type: ignore[operator]
        raise PerceptionInputError(f"{name}: expected a positive number, got {v!r}")


def _proposal_arrays(proposals: Sequence[SuctionProposal]) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) positions and unit normals, world frame; a bad proposal is named by its index."""
    if isinstance(proposals, (SuctionProposal, np.ndarray, str)) or not isinstance(proposals, Sequence):
        raise PerceptionInputError(f"proposals: expected a list of SuctionProposal, got {type(proposals).__name__}")
    for i, prop in enumerate(proposals):
        if not isinstance(prop, SuctionProposal):
            raise PerceptionInputError(f"proposals[{i}]: expected a SuctionProposal, got {type(prop).__name__}")
    arrays = []
    for name in ("position", "normal"):
        try:  # the common case in one step; a ragged or odd field is found below
            a = np.array([getattr(prop, name) for prop in proposals], dtype=float).reshape(len(proposals), -1)
        except (TypeError, ValueError):
            a = None
        if a is None or a.shape[1:] != (3,) or not np.isfinite(a).all():
            for i, prop in enumerate(proposals):
                v = getattr(prop, name)
                ok = np.ndim(v) == 1 and np.shape(v) == (3,)
                if not ok or not np.isfinite(np.asarray(v, dtype=float)).all():
                    raise PerceptionInputError(f"proposals[{i}].{name}: expected 3 finite numbers, got {v!r}")
        arrays.append(a if a is not None else np.zeros((0, 3)))
    pos, nrm = arrays
    norm = np.linalg.norm(nrm, axis=1)
    bad = np.flatnonzero(norm < 1e-9)
    if bad.size:
        i = int(bad[0])
        raise PerceptionInputError(f"proposals[{i}].normal: expected a non-zero vector, got {proposals[i].normal!r}")
    return pos.reshape(-1, 3), nrm.reshape(-1, 3) / norm.reshape(-1, 1)


# ------------------------------------------------------------------ the camera


class _Camera:
    """The view's projection and depth lookup, on arrays of camera-frame points."""

    def __init__(self, view: CameraView) -> None:
        self.depth = view.depth
        self.depth_flat = view.depth.ravel()
        self._nearest: float | None = None
        self.h, self.w = view.depth.shape
        K = view.K
        self.fx, self.skew, self.cx = float(K[0, 0]), float(K[0, 1]), float(K[0, 2])
        self.fy, self.cy = float(K[1, 1]), float(K[1, 2])
        self.R = view.cam_to_world[:3, :3]
        self.t = view.cam_to_world[:3, 3]

    def to_cam(self, p_world: np.ndarray) -> np.ndarray:
        return (p_world - self.t) @ self.R

    def rotate_to_cam(self, v_world: np.ndarray) -> np.ndarray:
        return v_world @ self.R

    def rotate_to_world(self, v_cam: np.ndarray) -> np.ndarray:
        return v_cam @ self.R.T

    def pixels(self, p_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Integer (u, v) of camera points (..., 3) and whether they land in the image in front."""
        z = p_cam[..., 2]
        ok = z > 1e-6
        zi = np.where(ok, 1.0 / np.where(ok, z, 1.0), 0.0)
        u = np.rint((self.fx * p_cam[..., 0] + self.skew * p_cam[..., 1]) * zi + self.cx)
        v = np.rint(self.fy * p_cam[..., 1] * zi + self.cy)
        ok &= (u >= 0) & (u < self.w) & (v >= 0) & (v < self.h)
        return np.where(ok, u, 0).astype(np.intp), np.where(ok, v, 0).astype(np.intp), ok

    def seen(self, u: np.ndarray, v: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame points seen at pixels (u, v) and whether there is one (depth > 0)."""
        d, xn, yn, ok = self.rays(u, v, ok)
        pts = np.empty(d.shape + (3,))
        pts[..., 0] = xn * d
        pts[..., 1] = yn * d
        pts[..., 2] = d
        return pts, ok

    def rays(self, u: np.ndarray, v: np.ndarray, ok: np.ndarray,
             dtype: type = np.float64) -> tuple[np.ndarray, ...]:
        """Depth and normalised ray (xn, yn) at pixels (u, v); ok where there is a reading."""
        d = np.take(self.depth_flat, v * self.w + u).astype(dtype, copy=False)
        ok = ok & (d > 0)
        yn = (v.astype(dtype) - dtype(self.cy)) * dtype(1.0 / self.fy)
        xn = (u.astype(dtype) - dtype(self.cx) - dtype(self.skew) * yn) * dtype(1.0 / self.fx)
        return d, xn, yn, ok

    @property
    def nearest(self) -> float:
        """A lower bound on the view's depth readings (every 4th pixel, less 2 cm)."""
        if self._nearest is None:
            d = self.depth[::4, ::4]
            d = d[d > 0]
            self._nearest = float(d.min()) - 0.02 if d.size else 0.0
        return self._nearest


def _visible(cam: _Camera, p0: np.ndarray, tol: float) -> np.ndarray:
    """(N,) whether each spot is the surface the view sees at its pixel (not hidden)."""
    u, v, ok = cam.pixels(p0)
    q, ok = cam.seen(u, v, ok)
    return ok & (np.linalg.norm(q - p0, axis=-1) <= tol)


def _tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) unit vectors e1, e2 with (e1, e2, n) orthonormal, per row of n."""
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(n, e1)


# ------------------------------------------------------------------- lip ring


def _lip_check(cam: _Camera, p0: np.ndarray, n0: np.ndarray, s: SealSettings, seg: "_Segments | None",
               spot: np.ndarray) -> dict[str, np.ndarray]:
    """Lip plane and ring support, for every proposal at once.

    Samples: the spot, a small centre ring (`centre_radius`) and two lip rings, at the lip
    radius R and at R + ring_margin, `ring_samples` angles each, on each proposal's
    tangent plane; every sample is projected into the view and replaced by the point seen
    there (a point of another segment than the spot's counts as no point: the lip would
    rest on a neighbour). The lip's plane is fitted to the lip rings only (a bellows lip
    seals on a dome or a cylinder as long as its rim lies in a plane), robustly: first to
    the points near the spot's height, then to those near that plane. Returns coverage
    (angles whose lip points lie within max_deviation of the plane), deviation (what
    min_coverage of the angles stay within), valley (the spot below the plane: the lip
    lands, the centre hangs over the surface), angle (the lip plane's normal against the
    proposal's normal and against the centre ring's plane: a ridge or a corner under the
    centre) and the fitted normal (camera frame, on the proposal normal's side).
    """
    R = s.cup_radius
    radii = np.array([0.0, s.centre_radius, R] + ([R + s.ring_margin] if s.ring_margin > 0 else []))
    ring = radii >= R
    ang = np.linspace(0.0, 2 * np.pi, s.ring_samples, endpoint=False)
    e1, e2 = _tangent_basis(n0)
    offs = (np.cos(ang)[None, None, :, None] * e1[:, None, None, :]
            + np.sin(ang)[None, None, :, None] * e2[:, None, None, :]) * radii[None, :, None, None]
    samples = p0[:, None, None, :] + offs  # (N, radii, angles, 3)
    u, v, ok = cam.pixels(samples)
    q, ok = cam.seen(u, v, ok)
    if seg is not None:
        ok &= seg.same_segment(u, v, spot[:, None, None])
    on_ring = ok & ring[None, :, None]
    height = np.abs(np.einsum("nrak,nk->nra", q - p0[:, None, None, :], n0))
    normal, centroid = _fit_planes(q, on_ring & (height <= 0.5 * R), n0)
    dev = np.abs(np.einsum("nrak,nk->nra", q - centroid[:, None, None, :], normal))
    normal, centroid = _fit_planes(q, on_ring & (dev <= 2.0 * s.max_deviation), normal)
    signed = np.einsum("nrak,nk->nra", q - centroid[:, None, None, :], normal)
    # per angle: the worse of its ring points, infinite without a reading (an edge or a hole)
    per_angle = np.where(on_ring, np.abs(signed), np.inf)[:, ring, :].max(axis=1)  # (N, angles)
    coverage = (per_angle <= s.max_deviation).mean(axis=1)
    # the deviation the required fraction of the lip stays within (the max when all of it)
    k = max(min(int(math.ceil(s.min_coverage * s.ring_samples)), s.ring_samples) - 1, 0)
    ring_dev = np.partition(per_angle, k, axis=1)[:, k]
    valley = np.where(ok[:, 0, 0], -signed[:, 0, 0], 0.0)  # spot below the lip's plane
    centre_normal, _ = _fit_planes(q[:, 1:2], ok[:, 1:2], normal)
    cos_local = np.clip(np.einsum("nk,nk->n", normal, n0), -1.0, 1.0)
    cos_centre = np.clip(np.einsum("nk,nk->n", normal, centre_normal), -1.0, 1.0)
    return {"coverage": coverage, "deviation": ring_dev, "valley": np.maximum(valley, 0.0),
            "angle": np.arccos(np.minimum(cos_local, cos_centre)), "normal": normal}


def _fit_planes(q: np.ndarray, w: np.ndarray, n0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares planes of the weighted points of each proposal: (N, 3) normals, centroids.

    Normals are oriented like `n0`; a proposal with fewer than 3 points keeps `n0`.
    """
    n = q.shape[0]
    pts = q.reshape(n, -1, 3)
    wf = w.reshape(n, -1).astype(np.float64)
    cnt = wf.sum(axis=1)
    c = np.einsum("ns,nsk->nk", wf, pts) / np.maximum(cnt, 1.0)[:, None]
    d = (pts - c[:, None, :]) * wf[:, :, None]
    cov = np.einsum("nsi,nsj->nij", d, pts - c[:, None, :])
    _, vecs = np.linalg.eigh(cov)
    normal = vecs[:, :, 0]
    normal *= np.where(np.einsum("nk,nk->n", normal, n0) < 0, -1.0, 1.0)[:, None]
    few = cnt < 3
    normal[few] = n0[few]
    return normal, c


# ------------------------------------------------------------------- corridor


def _corridor_blocking(cam: _Camera, p0: np.ndarray, axis: np.ndarray, s: SealSettings,
                       along: int = 48, across: int = 11) -> np.ndarray:
    """(N,) how many seen points stand inside each approach corridor above the spot.

    The corridor {p0 + t axis + r e : 0 <= t <= L, |r| <= tool_radius} projects into the
    image inside the segment between the projections of its two end points, thickened by
    the tool's radius in pixels at the nearer end; a fixed along x across grid over that
    rectangle is sampled, so every proposal costs the same. L is the tool's length, cut
    where the corridor comes closer to the camera than anything the view saw (no point
    can block it there). A seen point counts when it is within tool_radius of the axis
    and more than rise_tolerance above the spot.
    """
    rc = s.tool_radius
    z_clear = max(cam.nearest - rc, 0.05)  # nothing seen is closer to the camera than this
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(axis[:, 2] < 0, (p0[:, 2] - z_clear) / np.maximum(-axis[:, 2], 1e-9), np.inf)
    length = np.clip(np.minimum(s.corridor_length, room), 0.0, None)
    p1 = p0 + length[:, None] * axis
    c0, c1 = _subpixel(cam, p0), _subpixel(cam, p1)
    z_near = np.maximum(np.minimum(p0[:, 2], p1[:, 2]), 0.05)
    half = max(cam.fx, cam.fy) * rc / z_near  # pixels
    seg = c1 - c0
    seg_len = np.linalg.norm(seg, axis=1)
    d = np.where(seg_len[:, None] > 1e-6, seg / np.maximum(seg_len, 1e-9)[:, None], np.array([[1.0, 0.0]]))
    a = np.linspace(0.0, 1.0, along)[None, :] * (seg_len + 2 * half)[:, None] - half[:, None]  # (N, along)
    b = np.linspace(-1.0, 1.0, across)[None, :] * half[:, None]  # (N, across)
    # pixel = c0 + a d + b perp, perp = (-d_y, d_x); (N, along, across)
    c0, a, b, d = (x.astype(np.float32) for x in (c0, a, b, d))
    u = np.rint(c0[:, 0, None, None] + a[:, :, None] * d[:, 0, None, None] - b[:, None, :] * d[:, 1, None, None])
    v = np.rint(c0[:, 1, None, None] + a[:, :, None] * d[:, 1, None, None] + b[:, None, :] * d[:, 0, None, None])
    ok = (u >= 0) & (u < cam.w) & (v >= 0) & (v < cam.h)
    u = np.where(ok, u, 0).astype(np.intp)
    v = np.where(ok, v, 0).astype(np.intp)
    dep, xn, yn, ok = cam.rays(u, v, ok, np.float32)  # float32: half the memory traffic, um precision
    # q = dep (xn, yn, 1): height t = (q - p0).axis, squared distance to the axis |q - p0|^2 - t^2
    ax, ay, az = (axis[:, i, None, None].astype(np.float32) for i in range(3))
    px, py, pz = (p0[:, i, None, None].astype(np.float32) for i in range(3))
    rx, ry, rz = dep * xn - px, dep * yn - py, dep - pz
    t = rx * ax + ry * ay + rz * az
    r2 = rx * rx + ry * ry + rz * rz - t * t
    inside = ok & (t > np.float32(s.rise_tolerance)) & (t <= length[:, None, None].astype(np.float32)) & (
        r2 <= np.float32(rc * rc))
    return inside.sum(axis=(1, 2))


def _subpixel(cam: _Camera, p: np.ndarray) -> np.ndarray:
    """(N, 2) real pixel coordinates of camera points in front of the camera."""
    z = np.maximum(p[:, 2], 1e-6)
    u = (cam.fx * p[:, 0] + cam.skew * p[:, 1]) / z + cam.cx
    v = cam.fy * p[:, 1] / z + cam.cy
    return np.stack([u, v], axis=1)


# ---------------------------------------------------------------------- torque


class _Segments:
    """The view's object mask split into segments at depth discontinuities (half resolution).

    Neighbouring pixels whose depths differ by more than `jump` are cut apart (the farther
    pixel of the pair is left out, so the nearer object keeps its rim); 4-connected
    components of what remains are the segments. Half resolution keeps this a ~1 ms step;
    the segments only need to be good enough to place a centroid and a hull test.
    """

    def __init__(self, cam: _Camera, depth: np.ndarray, mask: np.ndarray, jump: float) -> None:
        self.cam = cam
        d = depth[::2, ::2]
        m = mask[::2, ::2] & (d > 0)
        cut = np.zeros_like(m)
        dx = d[:, 1:] - d[:, :-1]
        dy = d[1:, :] - d[:-1, :]
        cut[:, 1:] |= dx > jump  # the right pixel is farther
        cut[:, :-1] |= -dx > jump
        cut[1:, :] |= dy > jump
        cut[:-1, :] |= -dy > jump
        n_labels, labels = cv2.connectedComponents((m & ~cut).astype(np.uint8), connectivity=4)
        self.labels = labels
        # the segments' points at quarter resolution (every other pixel of the labels):
        # plenty for a centroid and for the hull test, at a quarter of the cost
        sub = labels[::2, ::2]
        flat = np.flatnonzero(sub.ravel())
        lab = sub.ravel()[flat]
        # points grouped by label (a 16-bit stable sort is a radix sort)
        order = np.argsort(lab.astype(np.uint16) if n_labels < 65536 else lab, kind="stable")
        flat, lab = flat[order], lab[order]
        sw = sub.shape[1]
        v, u = 4 * (flat // sw), 4 * (flat % sw)
        q, _ = cam.seen(u, v, np.ones(flat.shape, bool))
        self.points = q @ cam.R.T + cam.t  # (M, 3) world, grouped by label
        self.starts = np.searchsorted(lab, np.arange(n_labels + 1))
        count = np.maximum(np.diff(self.starts), 1).astype(np.float64)
        self.centroid_xy = np.stack([np.bincount(lab, weights=self.points[:, k], minlength=n_labels) / count
                                     for k in (0, 1)], axis=1)

    def same_segment(self, u: np.ndarray, v: np.ndarray, label: np.ndarray) -> np.ndarray:
        """Whether full-resolution pixels (u, v) lie in segment `label` (always True for label 0)."""
        hh, ww = self.labels.shape
        lab = self.labels[np.minimum(v // 2, hh - 1), np.minimum(u // 2, ww - 1)]
        return (lab == label) | (label == 0)

    def label_at(self, pos_world: np.ndarray) -> np.ndarray:
        """(N,) segment of each spot: its own half-resolution pixel, else a labelled 3 x 3 neighbour; 0 = none."""
        hh, ww = self.labels.shape
        u, v, ok = self.cam.pixels(self.cam.to_cam(pos_world))
        hu, hv = np.clip(u // 2, 0, ww - 1), np.clip(v // 2, 0, hh - 1)
        spot = np.where(ok, self.labels[hv, hu], 0)
        for du, dv in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1)):
            alt = self.labels[np.clip(hv + dv, 0, hh - 1), np.clip(hu + du, 0, ww - 1)]
            spot = np.where((spot == 0) & ok, alt, spot)
        return spot

    def levers(self, pos_world: np.ndarray, spot: np.ndarray) -> np.ndarray:
        """(N,) horizontal distance from each spot to its segment's centroid (0 without a segment).

        The weight acts at the centre of mass; seen from above, the centroid of the seen
        surface is where it is, horizontally, to within the object's unseen part.
        """
        c = self.centroid_xy[spot]
        lever = np.hypot(pos_world[:, 0] - c[:, 0], pos_world[:, 1] - c[:, 1])
        return np.where(spot > 0, lever, 0.0)

    def height_above(self, pos_world: np.ndarray, axis: np.ndarray, spot: np.ndarray, radius: float,
                     k: int) -> np.ndarray:
        """(N,) the k-th highest own-segment point within `radius` of each axis, above the spot (>= 0).

        A spot in a dent, a cavity or a valley of its own object is under the object's
        convex hull: the tool meets the rim or the hull first. Per segment, one
        (spots x points) product: segments hold a few thousand points.
        """
        out = np.zeros(len(pos_world))
        for lab in np.unique(spot[spot > 0]):
            idx = np.flatnonzero(spot == lab)
            pts = self.points[self.starts[lab]:self.starts[lab + 1]]
            rel = pts[None, :, :] - pos_world[idx, None, :]  # (k, m, 3)
            t = np.einsum("kmj,kj->km", rel, axis[idx])
            r2 = np.einsum("kmj,kmj->km", rel, rel) - t * t
            t = np.where(r2 <= radius * radius, t, 0.0)
            kk = min(k, t.shape[1])
            out[idx] = np.partition(t, t.shape[1] - kk, axis=1)[:, t.shape[1] - kk] if kk else 0.0
        return np.maximum(out, 0.0)


def _pit_height(cam: _Camera, p0: np.ndarray, axis: np.ndarray, s: SealSettings, samples: int = 16) -> np.ndarray:
    """(N,) how high the surroundings stand above each spot, in most directions.

    Along `samples` directions on the spot's tangent plane, points from 0.4 to 1.0 x
    `pit_radius` are projected into the view; per direction, the highest seen point above
    the plane is that direction's wall. Returned: the height that `pit_fraction` of the
    directions exceed. High all around = the inside of a mug or a narrow well between tall
    objects: the tool's path is walled in (and the arm above the tool is wider than it).
    Missing readings count as height 0 (no evidence of a wall).
    """
    ang = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    radii = s.pit_radius * np.linspace(0.4, 1.0, 7)
    e1, e2 = _tangent_basis(axis)
    dirs = np.cos(ang)[None, :, None] * e1[:, None, :] + np.sin(ang)[None, :, None] * e2[:, None, :]  # (N, A, 3)
    rings = p0[:, None, None, :] + radii[None, :, None, None] * dirs[:, None, :, :]  # (N, radii, A, 3)
    u, v, ok = cam.pixels(rings)
    q, ok = cam.seen(u, v, ok)
    wall = np.where(ok, np.einsum("nrak,nk->nra", q - p0[:, None, None, :], axis), 0.0).max(axis=1)  # (N, A)
    # the height exceeded by pit_fraction of the directions = their (1 - pit_fraction) quantile
    idx = int(np.clip(math.floor((1.0 - s.pit_fraction) * samples), 0, samples - 1))
    return np.maximum(np.sort(wall, axis=1)[:, idx], 0.0)
