"""Parallel-jaw grasp affordance: the geometric baseline of Zeng et al. (ARC 2017) on a heightmap.

The authors' baseline (`parallel-jaw-grasping/baseline/predict.m`) looks for "hills" in
the top-down heightmap: a grasp is good where both fingers fit into the space beside
an object that stands at least 2 cm above them, and its confidence is how much of the
region between the fingers that object fills. The original slides the two finger
rectangles over a 10-cell grid of centres with Python-speed loops; this module
evaluates every cell and 16 jaw angles at once with image operations:

* the heightmap is rotated (cv2.warpAffine, nearest) so that the jaws close along the
  image rows; then every finger and between-finger region is an axis-aligned
  rectangle;
* the finger regions' height is a rectangle maximum (one cv2.dilate per angle; each
  opening width reads it at two shifted positions);
* the between-finger fraction is a rectangle sum from an integral image of "cell is
  above the finger level", one per finger level that actually occurs;
* the results are rotated back onto the heightmap grid.

Flush grasps (one finger slid down between the object and the bin wall, the wall taking
the place of the other finger) are evaluated in bands along the four walls.

Rules (see docs/perception.md for the differences from predict.m):

* fingers are 6 cm along the jaw and 3.6 cm thick (across it); openings 3, 5, 7, 9,
  11 cm (the inner faces of the fingers are that far apart, centred on the cell);
* `g` = 3 x 3 median of the heightmap (drops single-cell speckle), `c` = 5 x 5 median
  (the object's height at the centre, the original's local-patch median);
* a grasp at (cell, angle, opening) is valid when c >= F + 2 cm, F = the maximum of `g`
  over both finger rectangles (outside the heightmap counts as infinitely high: the
  fingers must fit inside the bin); the smallest valid opening is kept;
* confidence = fraction of the between-finger rectangle (opening x 6 cm) whose `g` is
  above F rounded up to 5 mm (never 0 for a valid grasp); 0 = no valid grasp;
* angle of rotation index r = r x 22.5 degrees: the direction in which the jaws close,
  counter-clockwise from world +x about +z. Indices r and r + 8 are the same grasp
  (the jaws are symmetric); proposals use r < 8.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from perception.errors import PerceptionInputError
from perception.types import FLUSH_GRASP, GRASP_DOWN, Heightmap, GraspProposal

#: Number of jaw angles, 22.5 degrees apart (as the paper's FCN rotations).
N_ROTATIONS = 16
#: Finger size (metres): along the jaw (orthogonal to its motion) and across it.
FINGER_WIDTH = 0.06
FINGER_THICKNESS = 0.036
#: Openings tried, smallest first (metres).
GRASP_WIDTHS = (0.03, 0.05, 0.07, 0.09, 0.11)
#: How far the object must stand above the finger regions (metres).
MIN_HILL = 0.02
#: Finger footprints no higher than this (metres) stand on the bin floor (`floor_hill`).
FLOOR_LEVEL = 0.003
#: The finger level used for the confidence is rounded up to this step (metres).
LEVEL_STEP = 0.005
#: A flush grasp needs the object this close to the wall (metres): nearer than a
#: finger's thickness, so that no ordinary finger fits in between.
FLUSH_BAND = FINGER_THICKNESS

#: Gaussian (cells) of the tie-break between equal confidences in grasp_proposals.
TIE_SIGMA = 4.0

_BIG = np.float32(1e3)  # "infinitely high": outside the heightmap
WALLS = ("y_min", "y_max", "x_min", "x_max")


@dataclass
class GraspMap:
    """Dense parallel-jaw grasp evidence over a heightmap's grid.

    `confidence[r, row, col]` is the grasp-down confidence of a grasp centred on that
    cell with the jaws closing along angle r x 22.5 deg (0 = no valid grasp),
    `width[r, row, col]` its opening (metres, 0 where invalid). The flush arrays hold
    the same for flush grasps, non-zero only in the bands along the walls.
    """

    confidence: np.ndarray  # (16, R, C) float32 in [0, 1]
    width: np.ndarray  # (16, R, C) float32 metres
    flush_confidence: np.ndarray  # (16, R, C) float32 in [0, 1]
    flush_width: np.ndarray  # (16, R, C) float32 metres
    object_height: np.ndarray  # (R, C) float32: the 5 x 5 median height `c`, metres
    angles: np.ndarray  # (16,) radians
    heightmap: Heightmap


def _cells(length: float, res: float, name: str) -> int:
    n = int(round(length / res))
    if n < 1:
        raise PerceptionInputError(f"{name}: {length} m is less than one heightmap cell ({res} m)")
    return n


def _check_heightmap(heightmap: object) -> Heightmap:
    if not isinstance(heightmap, Heightmap):
        raise PerceptionInputError(f"heightmap: expected a Heightmap, got {type(heightmap).__name__}")
    h = heightmap.height
    if not isinstance(h, np.ndarray) or h.ndim != 2 or h.dtype != np.float32:
        raise PerceptionInputError(
            f"heightmap.height: expected an (R, C) float32 array, got {getattr(h, 'shape', None)} "
            f"{getattr(h, 'dtype', type(h).__name__)}"
        )
    if h.size == 0 or not np.isfinite(h).all() or float(h.min()) < 0:
        raise PerceptionInputError("heightmap.height: expected finite heights >= 0 (metres above the floor)")
    if not (np.isfinite(heightmap.resolution) and heightmap.resolution > 0):
        raise PerceptionInputError(f"heightmap.resolution: expected a positive cell size, got {heightmap.resolution}")
    return heightmap


def _shift_cols(a: np.ndarray, k: int, fill: float) -> np.ndarray:
    """out[:, x] = a[:, x + k], `fill` where x + k is outside."""
    out = np.full_like(a, fill)
    w = a.shape[1]
    if k >= 0:
        if k < w:
            out[:, : w - k] = a[:, k:]
    elif -k < w:
        out[:, -k:] = a[:, : w + k]
    return out


def _rect_fraction(g: np.ndarray, thresh: np.ndarray, y0: np.ndarray, y1: np.ndarray, x0: np.ndarray,
                   x1: np.ndarray) -> np.ndarray:
    """For each query i: fraction of the rectangle g[y0[i]:y1[i], x0[i]:x1[i]] above
    thresh[i] rounded up to LEVEL_STEP; one integral image per distinct level, and a
    valid grasp never scores 0."""
    out = np.zeros(y0.size, np.float32)
    if y0.size == 0:
        return out
    level = np.maximum(np.ceil(thresh / LEVEL_STEP - 1e-6), 0).astype(np.int64)
    H, W = g.shape
    y0, y1 = np.clip(y0, 0, H), np.clip(y1, 0, H)
    x0, x1 = np.clip(x0, 0, W), np.clip(x1, 0, W)
    area = np.maximum((y1 - y0) * (x1 - x0), 1).astype(np.float32)
    for lv in np.unique(level):
        q = np.flatnonzero(level == lv)
        above = (g > np.float32(lv * LEVEL_STEP)).view(np.uint8)
        S = cv2.integral(above)  # (H + 1, W + 1) int32
        s = S[y1[q], x1[q]] - S[y0[q], x1[q]] - S[y1[q], x0[q]] + S[y0[q], x0[q]]
        out[q] = s / area[q]
    return np.maximum(out, 1.0 / area)


def _rotation(theta: float, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """Affine maps between the heightmap (col, row) and a canvas whose +col is the jaw axis.

    Returns (to_map, to_canvas, canvas (rows, cols)): to_map takes canvas coordinates to
    heightmap coordinates (for warpAffine with WARP_INVERSE_MAP building the canvas),
    to_canvas the reverse.
    """
    R_, C_ = shape
    c, s = math.cos(theta), math.sin(theta)
    cw = int(math.ceil(abs(c) * C_ + abs(s) * R_ - 1e-9)) + 2
    ch = int(math.ceil(abs(s) * C_ + abs(c) * R_ - 1e-9)) + 2
    m0 = np.array([(C_ - 1) / 2.0, (R_ - 1) / 2.0])
    k0 = np.array([(cw - 1) / 2.0, (ch - 1) / 2.0])
    rot = np.array([[c, -s], [s, c]])  # canvas axis (1, 0) -> heightmap direction (cos, sin)
    to_map = np.hstack([rot, (m0 - rot @ k0)[:, None]])
    to_canvas = np.hstack([rot.T, (k0 - rot.T @ m0)[:, None]])
    return to_map, to_canvas, (ch, cw)


def _normal_grasps(g: np.ndarray, c: np.ndarray, theta: float, widths_px: list[int], length: int, thick: int,
                   min_hill: float, floor_hill: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(confidence, opening in cells) on the heightmap grid for jaws closing along theta."""
    shape = g.shape
    to_map, to_canvas, canvas = _rotation(theta, shape)
    flags = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
    gr = cv2.warpAffine(g, to_map, canvas[::-1], flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=float(_BIG))
    cr = cv2.warpAffine(c, to_map, canvas[::-1], flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    # D[y, x] = max of gr over rows y - length//2 .. + length - 1, cols x .. x + thick - 1.
    kernel = np.ones((length, thick), np.uint8)
    D = cv2.dilate(gr, kernel, anchor=(0, length // 2), borderType=cv2.BORDER_CONSTANT, borderValue=float(_BIG))
    best_w = np.zeros(canvas, np.int32)
    best_f = np.full(canvas, _BIG, np.float32)
    for w in widths_px:  # smallest opening first
        x0 = -(w // 2)  # first between-finger column relative to the centre
        F = np.maximum(_shift_cols(D, x0 + w, float(_BIG)), _shift_cols(D, x0 - thick, float(_BIG)))
        stands = cr >= F + np.float32(min_hill)
        if floor_hill is not None:  # both fingers on the floor: a thin object lying flat is enough
            stands |= (F <= np.float32(FLOOR_LEVEL)) & (cr >= np.float32(floor_hill))
        new = (best_w == 0) & stands
        best_w[new] = w
        best_f[new] = F[new]
    ys, xs = np.nonzero(best_w)
    ws = best_w[ys, xs]
    conf = np.zeros(canvas, np.float32)
    y0, x0 = ys - length // 2, xs - ws // 2
    conf[ys, xs] = _rect_fraction(gr, best_f[ys, xs], y0, y0 + length, x0, x0 + ws)
    back = (shape[1], shape[0])
    conf_m = cv2.warpAffine(conf, to_canvas, back, flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    width_m = cv2.warpAffine(best_w.astype(np.float32), to_canvas, back, flags=flags,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    return conf_m, width_m


def _wall_view(a: np.ndarray, wall: str) -> np.ndarray:
    """`a` arranged so that the wall is row 0 (a view)."""
    return {"y_min": a, "y_max": a[::-1], "x_min": a.T, "x_max": a.T[::-1]}[wall]


def _flush_grasps(g: np.ndarray, c: np.ndarray, wall: str, widths_px: list[int], length: int, thick: int,
                  band: int, offset: int, min_hill: float):
    """Flush grasps against one wall: (rows, cols, confidence, opening cells) on the heightmap grid."""
    gw, cw = _wall_view(g, wall), _wall_view(c, wall)
    n_rows, n_cols = gw.shape
    xs = np.arange(n_cols)
    lo_col = np.clip(xs - length // 2, 0, n_cols)
    hi_col = xs - length // 2 + length
    inside = (xs - length // 2 >= 0) & (hi_col <= n_cols)  # the finger's length fits along the wall
    hi_col = np.clip(hi_col, 0, n_cols)
    # Column-wise maxima over row ranges, then along the wall over the finger's length.
    kernel = np.ones((1, length), np.uint8)
    done = np.zeros(n_cols, bool)
    res_rows, res_cols, res_conf, res_w = [], [], [], []

    def along(rows: np.ndarray, border: float) -> np.ndarray:
        col_max = np.ascontiguousarray(rows.max(axis=0, keepdims=True))
        return cv2.dilate(col_max, kernel, anchor=(length // 2, 0), borderType=cv2.BORDER_CONSTANT,
                          borderValue=border)[0]

    for w in widths_px:
        f0, f1 = offset + w, offset + w + thick
        if f1 > n_rows:
            break
        obj = along(cw[offset: offset + min(w, band)], 0.0)  # the object, near the wall
        F = along(gw[f0:f1], float(_BIG))  # under the moving finger
        q = np.flatnonzero(~done & inside & (obj >= F + np.float32(min_hill)))
        if q.size:
            n = q.size
            frac = _rect_fraction(np.ascontiguousarray(gw), F[q], np.full(n, offset), np.full(n, offset + w),
                                  lo_col[q], hi_col[q])
            res_rows.append(np.full(n, offset + w // 2))
            res_cols.append(q)
            res_conf.append(frac)
            res_w.append(np.full(n, w))
            done[q] = True
    return res_rows, res_cols, res_conf, res_w


def _to_map_coords(rows: np.ndarray, cols: np.ndarray, wall: str, shape: tuple[int, int]):
    R_, C_ = shape
    if wall == "y_min":
        return rows, cols
    if wall == "y_max":
        return R_ - 1 - rows, cols
    if wall == "x_min":
        return cols, rows
    return cols, C_ - 1 - rows  # x_max


def grasp_affordance(
    heightmap: Heightmap,
    *,
    widths: tuple[float, ...] = GRASP_WIDTHS,
    finger_width: float = FINGER_WIDTH,
    finger_thickness: float = FINGER_THICKNESS,
    min_hill: float = MIN_HILL,
    flush: bool = True,
    flush_band: float = FLUSH_BAND,
    wall_margin: float = 0.0,
    floor_hill: float | None = None,
) -> GraspMap:
    """Dense parallel-jaw and flush grasp confidence over a heightmap (the ARC baseline).

    `heightmap` is typically `fuse_heightmap`'s output (filled missing depth at 3 cm
    included, so transparent objects can be grasped). `widths` are the openings tried,
    smallest first; `finger_width` runs along the jaw, `finger_thickness` across it.
    Flush grasps (`flush`) are looked for along the four edges of the heightmap, taken
    to be the bin walls moved `wall_margin` inwards, for objects within `flush_band`
    of a wall. See the module docstring for the exact rules. With `floor_hill`, a grasp
    whose finger footprints are both on the floor (no higher than `FLOOR_LEVEL`) needs
    the object to stand only `floor_hill` high instead of `min_hill` above them: thin
    objects lying flat (a pencil, a card case), which the finger tips reach down beside.
    """
    hm = _check_heightmap(heightmap)
    res = float(hm.resolution)
    try:
        widths = tuple(sorted(float(w) for w in widths))
    except TypeError as exc:
        raise PerceptionInputError(f"widths: expected a sequence of openings in metres, got {widths!r}") from exc
    if not widths or not all(np.isfinite(w) and w > 0 for w in widths):
        raise PerceptionInputError(f"widths: expected positive openings in metres, got {widths}")
    for name, v in (("finger_width", finger_width), ("finger_thickness", finger_thickness),
                    ("min_hill", min_hill), ("flush_band", flush_band)):
        if not (np.isfinite(v) and v > 0):
            raise PerceptionInputError(f"{name}: expected a positive length in metres, got {v}")
    if floor_hill is not None and not (np.isfinite(floor_hill) and floor_hill > FLOOR_LEVEL):
        raise PerceptionInputError(f"floor_hill: expected a height above {FLOOR_LEVEL} m, got {floor_hill}")
    if not (np.isfinite(wall_margin) and wall_margin >= 0):
        raise PerceptionInputError(f"wall_margin: expected a non-negative length in metres, got {wall_margin}")
    length = _cells(finger_width, res, "finger_width")
    thick = _cells(finger_thickness, res, "finger_thickness")
    widths_px = sorted({_cells(w, res, "widths") for w in widths})

    h = np.ascontiguousarray(hm.height, np.float32)
    g = cv2.medianBlur(h, 3)
    c = cv2.medianBlur(h, 5)
    R_, C_ = h.shape
    angles = np.arange(N_ROTATIONS) * (2.0 * math.pi / N_ROTATIONS)  # 22.5 degrees apart
    half = N_ROTATIONS // 2
    conf = np.zeros((N_ROTATIONS, R_, C_), np.float32)
    width = np.zeros((N_ROTATIONS, R_, C_), np.float32)
    for r in range(half):
        cm, wm = _normal_grasps(g, c, float(angles[r]), widths_px, length, thick, float(min_hill), floor_hill)
        conf[r], width[r] = cm, wm * np.float32(res)
    conf[half:], width[half:] = conf[:half], width[:half]

    fconf = np.zeros_like(conf)
    fwidth = np.zeros_like(width)
    if flush:
        offset = int(round(wall_margin / res))
        band = _cells(flush_band, res, "flush_band")
        for wall in WALLS:
            r = half // 2 if wall.startswith("y") else 0  # jaws close across the wall
            rows, cols, cf, wd = _flush_grasps(g, c, wall, widths_px, length, thick, band, offset, float(min_hill))
            for rr, cc, cff, ww in zip(rows, cols, cf, wd):
                mr, mc = _to_map_coords(rr, cc, wall, (R_, C_))
                better = cff > fconf[r, mr, mc]
                mr, mc = mr[better], mc[better]
                fconf[r, mr, mc] = cff[better]
                fwidth[r, mr, mc] = ww[better] * np.float32(res)
        fconf[half:], fwidth[half:] = fconf[:half], fwidth[:half]
    return GraspMap(confidence=conf, width=width, flush_confidence=fconf, flush_width=fwidth,
                    object_height=c, angles=angles, heightmap=hm)


def grasp_proposals(
    gmap: GraspMap,
    max_proposals: int = 20,
    min_distance_px: int = 10,
    *,
    min_score: float = 0.0,
    include_flush: bool = True,
) -> list[GraspProposal]:
    """Up to `max_proposals` grasps, best first, centres at least `min_distance_px` cells apart.

    Candidates: every (rotation r < 8, cell) with confidence > `min_score`, grasp-down
    and (with `include_flush`) flush. Order: confidence, then the confidence blurred
    with a Gaussian of sigma 4 cells (so that the middle of a plateau of equal scores
    comes first), then grasp-down before flush, then rotation and cell. A greedy pass keeps the
    best and drops every candidate closer than `min_distance_px` to a kept one, whatever
    its angle; `min_distance_px=0` keeps every candidate (to rank a whole map). `position` = world (x, y) of the cell centre and z = bounds.z[0] + the
    object's height there (`gmap.object_height`), `pixel` = (col, row) in the heightmap,
    `angle` = r x 22.5 deg, `width` = the opening.
    """
    if not isinstance(gmap, GraspMap):
        raise PerceptionInputError(f"gmap: expected a GraspMap, got {type(gmap).__name__}")
    if isinstance(max_proposals, bool) or int(max_proposals) != max_proposals or max_proposals < 0:
        raise PerceptionInputError(f"max_proposals: expected a non-negative integer, got {max_proposals}")
    if isinstance(min_distance_px, bool) or int(min_distance_px) != min_distance_px or min_distance_px < 0:
        raise PerceptionInputError(f"min_distance_px: expected a non-negative integer, got {min_distance_px}")
    if gmap.confidence.ndim != 3 or gmap.confidence.shape[0] != N_ROTATIONS:
        raise PerceptionInputError(f"gmap.confidence: expected ({N_ROTATIONS}, R, C), got {gmap.confidence.shape}")
    if max_proposals == 0:
        return []
    half = N_ROTATIONS // 2
    R_, C_ = gmap.confidence.shape[1:]
    sources = [(gmap.confidence, gmap.width, GRASP_DOWN, 0)]
    if include_flush:
        sources.append((gmap.flush_confidence, gmap.flush_width, FLUSH_GRASP, 1))
    parts = []
    for conf, width, prim, kind in sources:
        c8 = conf[:half]
        smooth = np.zeros_like(c8)
        for r in range(half):
            if c8[r].any():  # most angles of a sparse map have no grasp at all
                smooth[r] = cv2.GaussianBlur(c8[r], (0, 0), TIE_SIGMA, borderType=cv2.BORDER_CONSTANT)
        idx = np.flatnonzero(c8 > float(min_score))
        parts.append((idx, c8.ravel()[idx], smooth.ravel()[idx], width[:half].ravel()[idx], np.full(idx.size, kind)))
    idx, score, smooth, wid, kind = (np.concatenate(p) for p in zip(*parts))
    order = np.lexsort((idx, kind, -smooth, -score))
    idx, score, wid, kind = idx[order], score[order], wid[order], kind[order]
    r, rest = np.divmod(idx, R_ * C_)
    row, col = np.divmod(rest, C_)

    keep: list[int] = []
    if min_distance_px == 0:  # every candidate, e.g. to rank a whole map for evaluation
        keep = list(range(min(int(max_proposals), idx.size)))
    alive = np.ones(idx.size, bool) if min_distance_px else np.zeros(0, bool)
    r2 = float(min_distance_px) ** 2
    while len(keep) < max_proposals and alive.any():
        i = int(np.argmax(alive))
        keep.append(i)
        alive &= (row - row[i]) ** 2 + (col - col[i]) ** 2 >= r2
    hm = gmap.heightmap
    out = []
    for i in keep:
        x, y, _ = hm.cell_center(int(row[i]), int(col[i]))
        z = hm.bounds.z[0] + float(gmap.object_height[row[i], col[i]])
        out.append(GraspProposal(
            position=np.array([x, y, z]),
            angle=float(gmap.angles[r[i]]),
            width=float(wid[i]),
            primitive=FLUSH_GRASP if kind[i] else GRASP_DOWN,
            score=float(np.clip(score[i], 0.0, 1.0)),
            pixel=(int(col[i]), int(row[i])),
            rotation_index=int(r[i]),
        ))
    return out


def flush_sweep_clear(
    heightmap: Heightmap,
    proposals: list[GraspProposal],
    max_opening: float,
    *,
    wall_margin: float = 0.0,
    finger_width: float = FINGER_WIDTH,
    clear_height: float = MIN_HILL,
    slot: float = 0.0,
) -> list[GraspProposal]:
    """Drop flush grasps whose far finger would sweep another object into the grasp, or
    whose wall-side finger has no slot to slide into.

    A flush grasp starts with the jaws fully open (`max_opening`: the wall-side finger
    is then the gripper's outermost part, so it can slide along the wall); closing, the
    far finger travels from the full opening to the object and pushes whatever stands in
    between along, into the grasp, which then holds two objects by their edges and
    drops them. Kept: flush grasps whose swept band (from the proposed opening to the
    full one, `finger_width` along the wall) stays under `clear_height` above the bin
    floor; every other proposal passes unchanged, in order. With `slot` > 0, the cells
    from the wall (moved in by `wall_margin`) to `slot` further must be under
    `clear_height` too: an object touching the wall leaves the finger no way down.
    """
    hm = _check_heightmap(heightmap)
    if not (np.isfinite(max_opening) and max_opening > 0):
        raise PerceptionInputError(f"max_opening: expected a positive width in metres, got {max_opening}")
    res = float(hm.resolution)
    R_, C_ = hm.height.shape
    offset = int(round(wall_margin / res))
    half_len = _cells(finger_width, res, "finger_width") // 2
    full = int(round(max_opening / res))
    out = []
    for prop in proposals:
        if prop.primitive != FLUSH_GRASP:
            out.append(prop)
            continue
        col, row = prop.pixel
        gaps = {"y_min": row, "y_max": R_ - 1 - row, "x_min": col, "x_max": C_ - 1 - col}
        wall = min(gaps, key=gaps.get)
        view = _wall_view(hm.height, wall)  # the wall is row 0 of this view
        along = col if wall.startswith("y") else row  # the proposal's place along the wall, in the view
        cols = slice(max(0, along - half_len), along + half_len + 1)
        near = offset + int(round(prop.width / res))
        band = view[near: offset + full, cols]
        gap = view[offset: offset + int(round(slot / res)), cols]
        if all(a.size == 0 or float(np.nanmax(a)) < clear_height for a in (band, gap)):
            out.append(prop)
    return out
