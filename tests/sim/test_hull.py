"""Convex hulls and insets (sim.hull): the solid the cameras are shown behind a scan."""
import numpy as np
import pytest

from sim.hull import HullError, convex_hull, inset


def _signed_volume(points: np.ndarray, faces: np.ndarray) -> float:
    t = points[faces]
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


def test_the_hull_of_a_box_and_points_inside_it_is_the_box():
    rng = np.random.default_rng(1)
    corners = np.array([[x, y, z] for x in (0.0, 0.2) for y in (0.0, 0.1) for z in (0.0, 0.05)])
    points = np.vstack([rng.uniform(0, 1, (200, 3)) * [0.2, 0.1, 0.05], corners])
    faces = convex_hull(points)
    assert len(faces) == 12  # two triangles per side
    assert set(np.unique(faces)) == set(range(200, 208))  # only the corners
    assert _signed_volume(points, faces) == pytest.approx(0.2 * 0.1 * 0.05)  # > 0: wound outwards


def test_the_hull_is_closed_wound_outwards_and_holds_every_point():
    rng = np.random.default_rng(2)
    points = rng.normal(size=(1500, 3)) * [0.1, 0.05, 0.02]
    faces = convex_hull(points)
    edges = {(int(a), int(b)) for f in faces for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    assert all((b, a) in edges for a, b in edges)  # every edge is shared by two faces, run both ways
    t = points[faces]
    normals = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    above = np.einsum("fk,pk->fp", normals, points) - np.einsum("fk,fk->f", normals, t[:, 0])[:, None]
    assert above.max() < 1e-9  # no point outside any face
    assert (normals @ points.mean(axis=0) - np.einsum("fk,fk->f", normals, t[:, 0]) < 0).all()  # faces look away


@pytest.mark.parametrize("points, what", [
    (np.zeros((5, 3)), "one place"),
    (np.outer(np.arange(6.0), [1.0, 2.0, 3.0]), "one line"),
    (np.c_[np.random.default_rng(3).uniform(size=(20, 2)), np.zeros(20)], "one plane"),
])
def test_points_that_span_no_volume_are_refused(points, what):
    with pytest.raises(HullError, match=what):
        convex_hull(points)


def test_inset_moves_every_corner_inwards_by_the_depth():
    corners = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])
    faces = convex_hull(corners)
    moved = inset(corners, faces, 0.1)
    assert np.linalg.norm(moved - corners, axis=1) == pytest.approx(np.full(8, 0.1))
    assert ((moved > 0.0) & (moved < 1.0)).all()
    assert _signed_volume(moved, faces) < _signed_volume(corners, faces)
