"""perception.normals and perception.suction on exactly rendered synthetic scenes."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from perception.errors import PerceptionInputError
from perception.geometry import backproject, intrinsics_matrix
from perception.normals import estimate_normals
from perception.suction import SuctionMap, suction_affordance, suction_proposals
from perception.types import SUCTION_DOWN, SUCTION_SIDE, CameraView
from perception_scenes import Box, bounds_around, look_at, render, top_down

BIG = Box(lo=(-0.1, -0.1, 0.0), hi=(0.1, 0.1, 0.1))  # top seen 150 px wide from 0.5 m


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def test_tilted_plane_gives_its_normal_towards_the_camera():
    # Plane n . p = 1 in the camera frame, tilted 30 degrees about the camera y axis.
    n = np.array([np.sin(np.radians(30)), 0.0, -np.cos(np.radians(30))])  # faces the camera
    K = intrinsics_matrix(300.0, 300.0, 79.5, 59.5)
    v, u = np.mgrid[0:120, 0:160].astype(float)
    rays = np.stack([(u - 79.5) / 300, (v - 59.5) / 300, np.ones_like(u)], -1)
    depth = (-1.0 / (rays @ n)).astype(np.float32)  # p = depth * ray with n . p = -1
    normals = estimate_normals(backproject(depth, K))
    ok = np.isfinite(normals[..., 0])
    assert ok.mean() > 0.9
    assert angle_deg(normals[ok], n).max() < 0.5
    # The same plane with its normal stated the other way gives the same answer.
    assert (np.sum(normals[ok] * -backproject(depth, K)[ok], axis=-1) > 0).all()


def test_normals_face_the_camera_on_every_visible_face():
    T = look_at((-0.4, -0.3, 0.5), (0.0, 0.0, 0.05))
    view, sid = render(T, [BIG])
    smap = suction_affordance(view)  # no background: everything with depth is foreground
    ok = np.isfinite(smap.normals_world[..., 0])
    to_cam = T[:3, 3] - smap.points_world[ok]
    assert (np.sum(smap.normals_world[ok] * to_cam, axis=-1) > 0).all()
    # Away from face boundaries (the tangents span +-4 px after smoothing), each face's
    # normal is its world normal: box top +z, the -x face this camera sees, the floor +z.
    def inner(mask):
        return cv2.erode(mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool) & ok

    faces = [
        ((sid == 1) & (np.abs(smap.points_world[..., 2] - 0.1) < 1e-4), (0.0, 0.0, 1.0)),
        ((sid == 1) & (np.abs(smap.points_world[..., 0] + 0.1) < 1e-4), (-1.0, 0.0, 0.0)),
        ((sid == 1) & (np.abs(smap.points_world[..., 1] + 0.1) < 1e-4), (0.0, -1.0, 0.0)),
        (sid == 0, (0.0, 0.0, 1.0)),
    ]
    for face, normal in faces:
        sel = inner(face)
        assert sel.sum() > 100
        assert (angle_deg(smap.normals_world[sel], np.array(normal)) < 3).mean() > 0.97


@pytest.fixture(scope="module")
def box_scene():
    T = top_down(0.0, 0.0, 0.5)
    view, sid = render(T, [BIG])
    bg, _ = render(T, [])
    return view, bg, sid


def test_box_edge_has_lower_affordance_than_flat_top(box_scene):
    view, bg, sid = box_scene
    smap = suction_affordance(view, bg)
    a = smap.affordance
    assert a.dtype == np.float32 and a.shape == view.depth.shape
    assert a.min() >= 0.0 and a.max() <= 1.0
    rows, cols = np.nonzero(sid == 1)
    r_mid, c_mid = int(np.median(rows)), int(np.median(cols))
    centre = a[r_mid, c_mid]
    near_edge = a[r_mid, cols.min() + 3]
    assert centre > 0.9
    assert near_edge < 0.5 * centre
    # Foreground is the box only; the floor scores 0.
    assert (a[sid == 0] == 0).all()
    assert smap.valid[sid == 1].mean() > 0.9 and not smap.valid[sid == 0].any()


def test_affordance_is_zero_where_depth_is_missing(box_scene):
    view, bg, sid = box_scene
    depth = view.depth.copy()
    depth[110:130, 150:170] = 0.0  # a hole in the middle of the box top
    holed = CameraView(view.color, depth, view.K, view.cam_to_world)
    smap = suction_affordance(holed, bg)
    assert (smap.affordance[110:130, 150:170] == 0).all()
    assert np.isnan(smap.points_world[110:130, 150:170]).all()
    assert not smap.valid[110:130, 150:170].any()


def test_rim_of_the_foreground_scores_low_even_on_a_flat_surface():
    # A flat floor with only its left half foreground: as in the original, normals
    # outside the foreground count as 0 in the variance window, so the cup is kept
    # away from where the object (here: the mask) ends.
    view, _ = render(top_down(0.0, 0.0, 0.5), [])
    fg = np.zeros(view.depth.shape, bool)
    fg[:, :160] = True
    a = suction_affordance(view, foreground=fg).affordance
    assert a[120, 80] > 0.9
    assert a[120, 156] < 0.5 * a[120, 80]


def test_explicit_foreground_overrides_background(box_scene):
    view, bg, sid = box_scene
    only_left = np.zeros(sid.shape, bool)
    only_left[:, :160] = sid[:, :160] == 1
    smap = suction_affordance(view, bg, foreground=only_left)
    assert (smap.affordance[:, 160:] == 0).all()
    assert smap.affordance[:, :160].max() > 0.5


def test_proposals_on_the_box_top_are_suction_down_best_first(box_scene):
    view, bg, sid = box_scene
    smap = suction_affordance(view, bg)
    props = suction_proposals(smap, max_proposals=5, min_distance_px=15, view_index=3)
    assert 1 <= len(props) <= 5
    scores = [p.score for p in props]
    assert scores == sorted(scores, reverse=True) and all(0 <= s <= 1 for s in scores)
    best = props[0]
    assert best.primitive == SUCTION_DOWN and best.view == 3
    assert angle_deg(best.normal, np.array([0, 0, 1.0])) < 3
    assert abs(best.position[2] - 0.1) < 2e-3 and np.abs(best.position[:2]).max() < 0.06
    u, v = best.pixel
    assert sid[v, u] == 1
    px = np.array([p.pixel for p in props], float)
    d = np.linalg.norm(px[:, None] - px[None], axis=-1)
    assert (d[np.triu_indices(len(props), 1)] >= 15).all()


def test_proposals_respect_bounds(box_scene):
    view, bg, _ = box_scene
    smap = suction_affordance(view, bg)
    left_half = bounds_around(-0.05, 0.0, 0.05, 0.2, z0=0.0, z1=0.3)
    props = suction_proposals(smap, max_proposals=10, min_distance_px=10, bounds=left_half)
    assert props and all(-0.1 <= p.position[0] <= 0.0 for p in props)
    nowhere = bounds_around(0.0, 0.0, 0.2, 0.2, z0=0.2, z1=0.3)  # above the box
    assert suction_proposals(smap, bounds=nowhere) == []
    assert suction_proposals(smap, max_proposals=0) == []


def test_vertical_face_gives_suction_side():
    T = look_at((-0.6, 0.0, 0.15), (0.0, 0.0, 0.15))
    wall = Box(lo=(-0.1, -0.3, 0.0), hi=(0.1, 0.3, 0.4))
    view, sid = render(T, [wall], floor_z=None)
    smap = suction_affordance(view)
    props = suction_proposals(smap, max_proposals=3)
    assert props and all(p.primitive == SUCTION_SIDE for p in props)
    assert angle_deg(props[0].normal, np.array([-1.0, 0, 0])) < 3


def test_suction_rejects_bad_input(box_scene):
    view, bg, _ = box_scene
    with pytest.raises(PerceptionInputError, match="foreground"):
        suction_affordance(view, foreground=np.ones((5, 5), bool))
    with pytest.raises(PerceptionInputError, match="window"):
        suction_affordance(view, window=24)
    with pytest.raises(PerceptionInputError, match="smap"):
        suction_proposals("not a map")
    with pytest.raises(PerceptionInputError, match="view.depth"):
        suction_affordance(CameraView(view.color, -view.depth, view.K, view.cam_to_world))
    with pytest.raises(PerceptionInputError, match="points_cam"):
        estimate_normals(np.zeros((4, 4)))
    smap = suction_affordance(view, bg)
    with pytest.raises(PerceptionInputError, match="min_distance_px"):
        suction_proposals(smap, min_distance_px=0)
    assert isinstance(smap, SuctionMap)


def test_dense_proposals_cover_more_than_the_peaks(box_scene):
    """Without the peak test every valid pixel competes: more spots on the same surface,
    still best first and spaced, so a planner that suppresses a failed spot has others."""
    view, bg, sid = box_scene
    smap = suction_affordance(view, bg)
    peaks = suction_proposals(smap, max_proposals=50, min_distance_px=10)
    dense = suction_proposals(smap, max_proposals=50, min_distance_px=10, peaks_only=False)
    assert len(dense) > len(peaks)
    scores = [p.score for p in dense]
    assert scores == sorted(scores, reverse=True)
    assert dense[0].score == pytest.approx(peaks[0].score)
    px = np.array([p.pixel for p in dense], float)
    d = np.linalg.norm(px[:, None] - px[None], axis=-1)
    assert (d[np.triu_indices(len(dense), 1)] >= 10).all()
    assert all(smap.valid[v, u] for u, v in px.astype(int))
