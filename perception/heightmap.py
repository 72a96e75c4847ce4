"""Background subtraction and multi-view orthographic heightmap fusion (ARC 2017 style).

The grasping networks and the executive reason over a top-down heightmap of the bin:
each RGB-D view is back-projected to world, the *foreground* points (those that differ
from a capture of the empty bin) are binned into 2 mm cells along gravity, and the views
are fused by keeping the highest point per cell. Static geometry (floor, bin walls) is
removed by the background subtraction, so a non-foreground cell has height 0.

Exact rules (see docs/perception.md):

* foreground pixel = colour rule OR depth rule, as the original `getHeightmap.m`:
  colour: max over RGB channels of |input - background| / 255 >= 0.3
  (i.e. NOT all three channels differ by < 0.3; on uint8 that is a difference >= 77);
  depth: background depth != 0 AND |input depth - background depth| > 0.02 m
  (so a pixel whose depth went missing over a valid background counts as foreground;
  it contributes no point, having no depth, but feeds the missing-depth fill).
* floor levelling (default, with backgrounds): each camera's pose is first corrected by
  the rigid transform that puts the floor of its own background capture at z_min
  (`perception.floor`), because real calibrations disagree by centimetres.
* a view's point counts towards height when: depth > 0, (x, y) inside the bounds,
  foreground, and height > 0 (with backgrounds) or height > `floor_margin` (without
  backgrounds, where every point above the floor plus the margin is foreground).
* per view, foreground cell blobs smaller than `min_blob_cells` (8-connected) are
  dropped; views are then fused by per-cell maximum, and heights clipped to
  [0, z_max - z_min].
* colour of a cell = colour of the highest valid point (any view, foreground or not)
  landing in it; cells no view observed are black.
* missing depth: pixels with depth 0 over a valid background depth are projected at the
  background's depth; cells they land in that *no* view observed (and that survive the
  blob filter) are `filled` with `fill_missing_height` (3 cm, as in the paper: the
  transparent or black object is assumed to be there but low).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from perception.errors import PerceptionInputError
from perception._linear import PixelFunctionals
from perception.floor import _correction_from_plane, _fit_floor_plane, _with_pose
from perception.geometry import validate_bounds, validate_view
from perception.types import Bounds, CameraView, Heightmap

#: Defaults of the original ARC code.
COLOR_THRESHOLD = 0.3
DEPTH_THRESHOLD = 0.02


def _check_pair(view: CameraView, background: CameraView, vname: str, bname: str) -> tuple[CameraView, CameraView]:
    view = validate_view(view, vname)
    background = validate_view(background, bname)
    if background.depth.shape != view.depth.shape:
        raise PerceptionInputError(
            f"{bname}: expected the same image size as {vname} {view.depth.shape}, got {background.depth.shape}"
        )
    return view, background


def _color_threshold_u8(color_threshold: float) -> int:
    """Smallest uint8 difference d with d / 255 >= threshold."""
    if not (0.0 < color_threshold <= 1.0):
        raise PerceptionInputError(f"color_threshold: expected a value in (0, 1], got {color_threshold}")
    return int(math.ceil(color_threshold * 255.0 - 1e-9))


def _color_changed(color: np.ndarray, bg_color: np.ndarray, t: int) -> np.ndarray:
    diff = cv2.absdiff(color, bg_color)
    return np.maximum(np.maximum(diff[..., 0], diff[..., 1]), diff[..., 2]) >= t


def _depth_changed(depth: np.ndarray, bg_depth: np.ndarray, depth_threshold: float) -> np.ndarray:
    return (bg_depth != 0) & (np.abs(depth - bg_depth) > np.float32(depth_threshold))


def foreground_mask(
    view: CameraView,
    background: CameraView,
    color_threshold: float = COLOR_THRESHOLD,
    depth_threshold: float = DEPTH_THRESHOLD,
) -> np.ndarray:
    """(H, W) bool: pixels where `view` differs from the empty-bin `background` capture.

    foreground = (max_c |color_c - bg_color_c| / 255 >= color_threshold)
                 OR (bg_depth != 0 AND |depth - bg_depth| > depth_threshold).
    This is the original ARC rule `~(sum(abs(c - bg) < 0.3, 3) == 3) | (bgD ~= 0 &
    abs(D - bgD) > 0.02)`. Note a pixel that lost its depth over a valid background is
    foreground by the depth rule; combine with `depth > 0` where a 3-D point is needed.
    """
    view, background = _check_pair(view, background, "view", "background")
    if not depth_threshold > 0:
        raise PerceptionInputError(f"depth_threshold: expected a positive distance in metres, got {depth_threshold}")
    fg = _color_changed(view.color, background.color, _color_threshold_u8(color_threshold))
    fg |= _depth_changed(view.depth, background.depth, depth_threshold)
    return fg


# ----------------------------------------------------------------------- fusion

#: Colour ranking key: height quantised to 0.1 mm in the high bits, pixel in the low.
_KEY_SCALE = 1e4
_KEY_OFFSET = 1 << 17  # heights within +-13 m of the floor rank correctly


def _grid_shape(bounds: Bounds, resolution: float) -> tuple[int, int]:
    cols = int(round((bounds.x[1] - bounds.x[0]) / resolution))
    rows = int(round((bounds.y[1] - bounds.y[0]) / resolution))
    if rows < 1 or cols < 1:
        raise PerceptionInputError(f"resolution: {resolution} m is coarser than the bounds {bounds}")
    return rows, cols


def _cell_functionals(bounds: Bounds, res: float) -> tuple[tuple, tuple]:
    """(w, c) of the fractional column (x - x0) / res and row (y - y0) / res."""
    inv = 1.0 / res
    return ((inv, 0.0, 0.0), -bounds.x[0] * inv), ((0.0, inv, 0.0), -bounds.y[0] * inv)


def _in_grid(fc: np.ndarray, fr: np.ndarray, ok: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices of entries with `ok` whose (fc, fr) lies in the grid, and their cells.

    Cell (row, col) covers x in [x0 + col res, x0 + (col + 1) res), same for y / row.
    `0 <= f < n` is tested on the float32 bit patterns as uint32: non-negative floats
    order like their bits, negative ones (sign bit set) and NaN compare above any
    finite bound, so one comparison replaces two. `ok` is overwritten.
    """
    rows, cols = shape
    tmp = np.less(fc.view(np.uint32), np.float32(cols).view(np.uint32))
    ok &= tmp
    np.less(fr.view(np.uint32), np.float32(rows).view(np.uint32), out=tmp)
    ok &= tmp
    sel = np.flatnonzero(ok)
    c = fc.ravel()[sel].astype(np.intp)
    r = fr.ravel()[sel].astype(np.intp)
    r *= cols
    r += c
    return sel, r


def _same_camera(a: CameraView, b: CameraView) -> bool:
    return bool(np.array_equal(a.K, b.K) and np.array_equal(a.cam_to_world, b.cam_to_world))


def _drop_small_blobs(mask: np.ndarray, min_cells: int) -> np.ndarray:
    """`mask` without its 8-connected components of fewer than `min_cells` cells."""
    if min_cells <= 1 or not mask.any():
        return mask
    _, labels, stats, _ = cv2.connectedComponentsWithStats(mask.view(np.uint8), connectivity=8)
    big = stats[:, cv2.CC_STAT_AREA] >= min_cells
    big[0] = False
    return big[labels]


def _check_inputs(views, backgrounds, bounds, resolution, fill_missing_height, min_blob_cells, floor_margin,
                  color_threshold, depth_threshold):
    bounds = validate_bounds(bounds)
    if isinstance(views, CameraView) or not isinstance(views, Sequence) or len(views) == 0:
        raise PerceptionInputError("views: expected a non-empty sequence of CameraView")
    if backgrounds is not None and (
        isinstance(backgrounds, CameraView) or not isinstance(backgrounds, Sequence) or len(backgrounds) != len(views)
    ):
        raise PerceptionInputError(f"backgrounds: expected None or a sequence of one CameraView per view ({len(views)})")
    for name, value, ok in (
        ("resolution", resolution, np.isfinite(resolution) and resolution > 0),
        ("fill_missing_height", fill_missing_height, np.isfinite(fill_missing_height) and fill_missing_height >= 0),
        ("floor_margin", floor_margin, np.isfinite(floor_margin) and floor_margin >= 0),
        ("depth_threshold", depth_threshold, np.isfinite(depth_threshold) and depth_threshold > 0),
    ):
        if not ok:
            raise PerceptionInputError(f"{name}: expected a finite non-negative length in metres, got {value}")
    if isinstance(min_blob_cells, bool) or int(min_blob_cells) != min_blob_cells or min_blob_cells < 0:
        raise PerceptionInputError(f"min_blob_cells: expected a non-negative integer, got {min_blob_cells}")
    t = _color_threshold_u8(color_threshold)
    pairs = []
    for i, view in enumerate(views):
        if backgrounds is None:
            pairs.append((validate_view(view, f"views[{i}]"), None))
        else:
            pairs.append(_check_pair(view, backgrounds[i], f"views[{i}]", f"backgrounds[{i}]"))
    return bounds, pairs, t


@dataclass
class _ViewSplat:
    """One view's contribution to the grid, before fusion (all flat, n_cells long)."""

    observed: np.ndarray  # bool: a valid point landed here
    top_key: np.ndarray  # int64: (quantised height << pix_bits) | global pixel, -1 if none
    height: np.ndarray  # float32: highest foreground point, 0 outside kept blobs
    foreground: np.ndarray  # bool: foreground cells after blob removal
    missing: np.ndarray  # bool: missing-depth pixels projected here


def _splat_view(view: CameraView, bg: CameraView | None, bounds: Bounds, shape: tuple[int, int], resolution: float,
                pix_offset: int, pix_bits: int, level_floor: bool, floor_margin: float, t_color: int,
                depth_threshold: float, min_blob_cells: int) -> _ViewSplat:
    if level_floor and bg is not None:
        # Inputs are validated by fuse_heightmap: use the non-checking internals.
        correction = _correction_from_plane(_fit_floor_plane(bg, bounds, 0.6, 8), bounds)
        view, bg = _with_pose(view, correction), _with_pose(bg, correction)
    n_cells = shape[0] * shape[1]
    col_f, row_f = _cell_functionals(bounds, resolution)
    depth = view.depth
    lin = PixelFunctionals(view.K, view.cam_to_world, depth.shape)
    sel, cell = _in_grid(lin.full(depth, *col_f), lin.full(depth, *row_f), depth > 0, shape)
    observed = np.zeros(n_cells, bool)
    observed[cell] = True

    hs = lin.full(depth, (0.0, 0.0, 1.0), -bounds.z[0]).ravel()[sel]

    # Colour ranking: one integer max per cell carries both height and pixel.
    key = np.clip(hs * np.float32(_KEY_SCALE), -_KEY_OFFSET, _KEY_OFFSET - 1).astype(np.int64)
    key += _KEY_OFFSET
    key <<= pix_bits
    key |= sel + pix_offset
    top_key = np.full(n_cells, -1, np.int64)
    np.maximum.at(top_key, cell, key)

    # Foreground points: the ARC colour-or-depth rule, or height above the margin.
    if bg is not None:
        # Colour rule on the image (cheap uint8), depth rule only at the selected points.
        fgp = _color_changed(view.color, bg.color, t_color).ravel()[sel]
        fgp |= _depth_changed(depth.ravel()[sel], bg.depth.ravel()[sel], depth_threshold)
        fgp &= hs > 0
    else:
        fgp = hs > np.float32(floor_margin)
    fcell = cell[fgp]
    height = np.zeros(n_cells, np.float32)
    np.maximum.at(height, fcell, hs[fgp])
    fg = np.zeros(n_cells, bool)
    fg[fcell] = True
    fg = _drop_small_blobs(fg.reshape(shape), min_blob_cells).ravel()
    height[~fg] = 0.0

    # Missing depth over a valid background, projected at the background's depth.
    missing = np.zeros(n_cells, bool)
    if bg is not None:
        gap = np.flatnonzero((depth == 0) & (bg.depth > 0))
        if gap.size:
            blin = lin if _same_camera(view, bg) else PixelFunctionals(bg.K, bg.cam_to_world, depth.shape)
            bflat = bg.depth.ravel()
            _, mcell = _in_grid(blin.at(bflat, gap, *col_f), blin.at(bflat, gap, *row_f),
                                np.ones(gap.size, bool), shape)
            missing[mcell] = True
    return _ViewSplat(observed, top_key, height, fg, missing)


def fuse_heightmap(
    views: Sequence[CameraView],
    backgrounds: Sequence[CameraView] | None,
    bounds: Bounds,
    resolution: float = 0.002,
    fill_missing_height: float = 0.03,
    min_blob_cells: int = 50,
    *,
    level_floor: bool = True,
    floor_margin: float = 0.01,
    color_threshold: float = COLOR_THRESHOLD,
    depth_threshold: float = DEPTH_THRESHOLD,
) -> Heightmap:
    """Fuse registered RGB-D views into one top-down heightmap over `bounds`.

    `backgrounds[i]` is the empty-bin capture of `views[i]`'s camera, or None for no
    background subtraction: then points more than `floor_margin` above the floor are
    foreground and missing depth is not filled. `level_floor` (default on; needs
    backgrounds) first corrects each camera's pose so that the floor of its own
    empty-bin capture lies at z_min (`perception.floor.floor_correction`), so cameras
    whose calibrations disagree on the floor still agree on object heights; off gives
    the original height = z - z_min with the poses as given. Exact rules in the
    module docstring.
    """
    bounds, pairs, t_color = _check_inputs(
        views, backgrounds, bounds, resolution, fill_missing_height, min_blob_cells, floor_margin,
        color_threshold, depth_threshold,
    )
    shape = _grid_shape(bounds, resolution)
    n_cells = shape[0] * shape[1]
    z_range = bounds.z[1] - bounds.z[0]
    offsets = np.cumsum([0] + [v.depth.size for v, _ in pairs])
    pix_bits = int(offsets[-1]).bit_length()

    def splat(i: int) -> _ViewSplat:
        view, bg = pairs[i]
        return _splat_view(view, bg, bounds, shape, float(resolution), int(offsets[i]), pix_bits, level_floor,
                           float(floor_margin), t_color, float(depth_threshold), int(min_blob_cells))

    splats = [splat(i) for i in range(len(pairs))]
    height, observed, missing, top_key = splats[0].height, splats[0].observed, splats[0].missing, splats[0].top_key
    foreground = splats[0].foreground
    for sp in splats[1:]:
        np.maximum(height, sp.height, out=height)
        np.maximum(top_key, sp.top_key, out=top_key)
        observed |= sp.observed
        missing |= sp.missing
        foreground |= sp.foreground

    # Colour of each cell's highest point, gathered once per cell.
    color = np.zeros((n_cells, 3), np.uint8)
    seen = np.flatnonzero(top_key >= 0)
    winner = top_key[seen] & ((1 << pix_bits) - 1)
    for i, (view, _) in enumerate(pairs):
        mine = (winner >= offsets[i]) & (winner < offsets[i + 1])
        cells, pix = seen[mine], winner[mine] - offsets[i]
        flat = view.color.reshape(-1, 3)
        for ch in range(3):  # three 1-D gathers beat one gather of 3-byte rows
            color[cells, ch] = flat[pix, ch]

    np.clip(height, 0.0, z_range, out=height)
    filled = _drop_small_blobs((missing & ~observed).reshape(shape), int(min_blob_cells))
    height = height.reshape(shape)
    height[filled] = min(float(fill_missing_height), z_range)
    return Heightmap(
        color=color.reshape(shape + (3,)),
        height=height,
        foreground=foreground.reshape(shape),
        observed=observed.reshape(shape),
        filled=filled,
        bounds=bounds,
        resolution=float(resolution),
    )
