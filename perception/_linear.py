"""Fast evaluation of world-frame linear functionals of back-projected pixels (private).

A pixel (u, v) at depth d sits at p = t + d R K^-1 (u, v, 1). Any functional w . p + c
is therefore d * F(u, v) + (w . t + c), and because K^-1 (u, v, 1) =
(xr[u] - k yr[v], yr[v], 1) (k = skew / fx), F(u, v) = A[u] + B[v] is separable. A
heightmap column index, row index or height then costs one broadcast add and one
multiply-add per pixel instead of a 3x3 matrix product over the image: that is most of
what keeps two-view fusion under 10 ms. `pixel_table` memoises the full (H, W) table
A[u] + B[v] per camera, so a fixed camera pays the broadcast once. Inputs are assumed
validated by the caller.
"""
from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np


class PixelFunctionals:
    """w . p_world + c for the pixels of one camera (K, cam_to_world, image shape)."""

    def __init__(self, K: np.ndarray, cam_to_world: np.ndarray, shape: tuple[int, int]):
        h, w = shape
        fx, s, cx = K[0]
        fy, cy = K[1, 1], K[1, 2]
        self.xr = (np.arange(w, dtype=np.float64) - cx) / fx
        self.yr = (np.arange(h, dtype=np.float64) - cy) / fy
        self.k = s / fx
        self.R = np.asarray(cam_to_world, np.float64)[:3, :3]
        self.t = np.asarray(cam_to_world, np.float64)[:3, 3]
        self.shape = shape

    def terms(self, w: tuple[float, float, float], c: float) -> tuple[np.ndarray, np.ndarray, np.float32]:
        """Column term A (W,), row term B (H,) and constant of d * (A[u] + B[v]) + const."""
        g = np.asarray(w, np.float64) @ self.R
        col = (g[0] * self.xr).astype(np.float32)
        row = ((g[1] - g[0] * self.k) * self.yr + g[2]).astype(np.float32)
        return col, row, np.float32(float(np.dot(w, self.t)) + c)

    def full(self, depth: np.ndarray, w: tuple[float, float, float], c: float) -> np.ndarray:
        """(H, W) float32 value at every pixel (meaningless where depth is 0)."""
        col, row, c0 = self.terms(w, c)
        out = np.add(col[None, :], row[:, None])
        out *= depth
        out += c0
        return out

    def at(self, depth_flat: np.ndarray, idx: np.ndarray, w: tuple[float, float, float], c: float) -> np.ndarray:
        """Value at flat pixel indices `idx` (depth_flat = depth.ravel())."""
        col, row, c0 = self.terms(w, c)
        v = idx // self.shape[1]  # np.divmod is ~4x slower than // and a multiply
        u = idx - v * self.shape[1]
        out = col[u]
        out += row[v]
        out *= depth_flat[idx]
        out += c0
        return out


# ------------------------------------------------------------------ table cache

#: Cached per-camera tables (each H x W float32: 1.2 MB for 640 x 480).
_TABLE_CACHE_SIZE = 24
_tables: OrderedDict = OrderedDict()
_tables_lock = threading.Lock()


def pixel_table(K: np.ndarray, cam_to_world: np.ndarray, shape: tuple[int, int],
                w: tuple[float, float, float], c: float) -> tuple[np.ndarray, np.float32]:
    """(F, c0) with F the flat (H*W,) float32 table of A[u] + B[v] and the constant c0,
    so that the functional at pixel i with depth d is d * F[i] + c0.

    Memoised on (K, pose, shape, w, c): a fixed camera builds its tables once. The
    returned table is shared and read-only.
    """
    key = (np.asarray(K, np.float64).tobytes(), np.asarray(cam_to_world, np.float64).tobytes(), tuple(shape),
           tuple(float(q) for q in w), float(c))
    with _tables_lock:
        hit = _tables.get(key)
        if hit is not None:
            _tables.move_to_end(key)
            return hit
    col, row, c0 = PixelFunctionals(K, cam_to_world, shape).terms(w, c)
    table = np.add(col[None, :], row[:, None]).ravel()
    table.flags.writeable = False
    with _tables_lock:
        _tables[key] = (table, c0)
        while len(_tables) > _TABLE_CACHE_SIZE:
            _tables.popitem(last=False)
    return table, c0
