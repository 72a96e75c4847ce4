"""Convex hulls of point sets and polyhedra moved inwards: what an item's collision shape
looks like, so that the cameras can be shown it.

pybullet collides a packaged item as the convex hull of its scan, and every other item
as V-HACD's hulls; the scans themselves have holes (sides a turntable capture never
saw). `sim.item_assets` puts the collision hulls, moved a few millimetres inwards, behind
the scan's visual, so that a camera looking into a hole sees the solid the physics has
there instead of the floor behind the item. Only numpy: an incremental hull (each
point outside the current hull adds the faces from its horizon), fine for the few
thousand vertices of a decimated scan.
"""
from __future__ import annotations

import numpy as np


class HullError(ValueError):
    """Points that span no volume (all on one plane, a line or a point)."""


def convex_hull(points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Triangles (F x 3 indices into `points`) of the convex hull, each wound
    counter-clockwise seen from outside. Points within `tol` (metres) of a face count
    as on it. Raises HullError for points that span no volume."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4 or not np.isfinite(pts).all():
        raise HullError(f"expected at least 4 finite 3-D points, got an array of shape {pts.shape}")
    scale = float(np.ptp(pts, axis=0).max())
    tol = max(tol, 1e-12 * scale)
    start = _simplex(pts, tol)
    faces: list[tuple[int, int, int]] = []
    normals: list[np.ndarray] = []
    offsets: list[float] = []
    alive: list[bool] = []
    outside: list[np.ndarray] = []
    edges: dict[tuple[int, int], int] = {}  # directed edge -> the face that runs it

    def add(a: int, b: int, c: int) -> int:
        n = np.cross(pts[b] - pts[a], pts[c] - pts[a])
        n /= np.linalg.norm(n)
        faces.append((a, b, c))
        normals.append(n)
        offsets.append(float(n @ pts[a]))
        alive.append(True)
        outside.append(np.empty(0, dtype=np.int64))
        k = len(faces) - 1
        for e in ((a, b), (b, c), (c, a)):
            edges[e] = k
        return k

    centre = pts[list(start)].mean(axis=0)
    for a, b, c in ((0, 1, 2), (0, 3, 1), (0, 2, 3), (1, 3, 2)):
        i, j, k = start[a], start[b], start[c]
        if np.cross(pts[j] - pts[i], pts[k] - pts[i]) @ (pts[i] - centre) < 0:
            j, k = k, j
        add(i, j, k)
    _assign(pts, np.setdiff1d(np.arange(len(pts)), start), list(range(4)), normals, offsets, outside, tol)

    pending = [k for k in range(len(faces)) if len(outside[k])]
    while pending:
        k = pending.pop()
        if not alive[k] or not len(outside[k]):
            continue
        cand = outside[k]
        eye = int(cand[np.argmax(pts[cand] @ normals[k] - offsets[k])])
        live = [f for f in range(len(faces)) if alive[f]]
        lit = [f for f in live if pts[eye] @ normals[f] - offsets[f] > tol]
        lit_set = set(lit)
        horizon = [(a, b) for f in lit for a, b in _edges(faces[f]) if edges.get((b, a)) not in lit_set]
        orphans = np.unique(np.concatenate([outside[f] for f in lit]))
        for f in lit:
            alive[f] = False
            for e in _edges(faces[f]):
                if edges.get(e) == f:
                    del edges[e]
        new = [add(a, b, eye) for a, b in horizon]
        _assign(pts, orphans[orphans != eye], new, normals, offsets, outside, tol)
        pending.extend(f for f in new if len(outside[f]))
    return np.array([faces[f] for f in range(len(faces)) if alive[f]], dtype=np.int64)


def inset(vertices: np.ndarray, faces: np.ndarray, depth: float) -> np.ndarray:
    """The vertices of a closed, outward-wound polyhedron each moved `depth` metres
    inwards along its normal (the area-weighted mean of its faces' normals)."""
    v = np.asarray(vertices, dtype=np.float64)
    tri = v[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length: twice the area
    vn = np.zeros_like(v)
    for corner in range(3):
        np.add.at(vn, faces[:, corner], n)
    length = np.linalg.norm(vn, axis=1, keepdims=True)
    return v - depth * np.divide(vn, length, out=np.zeros_like(vn), where=length > 0)


def _edges(face: tuple[int, int, int]):
    a, b, c = face
    return ((a, b), (b, c), (c, a))


def _simplex(pts: np.ndarray, tol: float) -> tuple[int, int, int, int]:
    """Four points spanning a tetrahedron of some volume."""
    i0 = int(np.argmin(pts[:, 0]))
    i1 = int(np.argmax(np.linalg.norm(pts - pts[i0], axis=1)))
    d = pts[i1] - pts[i0]
    if np.linalg.norm(d) <= tol:
        raise HullError("the points are all in one place")
    off_line = np.linalg.norm(np.cross(pts - pts[i0], d), axis=1) / np.linalg.norm(d)
    i2 = int(np.argmax(off_line))
    if off_line[i2] <= tol:
        raise HullError("the points lie on one line")
    n = np.cross(d, pts[i2] - pts[i0])
    n /= np.linalg.norm(n)
    off_plane = np.abs((pts - pts[i0]) @ n)
    i3 = int(np.argmax(off_plane))
    if off_plane[i3] <= tol:
        raise HullError("the points lie in one plane")
    return i0, i1, i2, i3


def _assign(pts, candidates, new_faces, normals, offsets, outside, tol) -> None:
    """Give each candidate point to the new face it is farthest above (none if inside)."""
    if not len(candidates) or not new_faces:
        return
    n = np.stack([normals[f] for f in new_faces])
    o = np.array([offsets[f] for f in new_faces])
    dist = pts[candidates] @ n.T - o
    best = np.argmax(dist, axis=1)
    above = dist[np.arange(len(candidates)), best] > tol
    for j, f in enumerate(new_faces):
        outside[f] = candidates[above & (best == j)]
