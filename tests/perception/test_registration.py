"""Registering the bin cameras on the empty bin (perception.registration).

The synthetic bin: a floor and four walls, seen from opposite sides as the ARC cell's
two cameras see theirs; one camera's calibration is wrong by known amounts. The real
ARC 2017 two-view capture: registered, no object appears twice.
"""
from __future__ import annotations

import logging

import cv2
import numpy as np
import pytest

from perception.floor import _with_pose
from perception.heightmap import fuse_heightmap
from perception.registration import register_bin_cameras, registered_views
from perception.types import CameraView
from perception_scenes import Box, bounds_around, look_at, render

INNER_X, INNER_Y, WALL, WALL_H = 0.20, 0.15, 0.01, 0.15
BOUNDS = bounds_around(0.0, 0.0, INNER_X, INNER_Y)
GREY = (120, 120, 120)
WALLS = [
    Box((-INNER_X - WALL, -INNER_Y - WALL, 0.0), (-INNER_X, INNER_Y + WALL, WALL_H), GREY),
    Box((INNER_X, -INNER_Y - WALL, 0.0), (INNER_X + WALL, INNER_Y + WALL, WALL_H), GREY),
    Box((-INNER_X, -INNER_Y - WALL, 0.0), (INNER_X, -INNER_Y, WALL_H), GREY),
    Box((-INNER_X, INNER_Y, 0.0), (INNER_X, INNER_Y + WALL, WALL_H), GREY),
]
K = np.array([[600.0, 0.0, 319.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]])  # a 640 x 480 SR300
CAMS = [look_at((0.32, 0.02, 0.45), (-0.05, 0.0, 0.0)), look_at((-0.32, -0.02, 0.45), (0.05, 0.0, 0.0))]


def pose_error(shift=(0.0, 0.0, 0.0), yaw_deg=0.0, tilt_deg=0.0) -> np.ndarray:
    """A calibration error: turn about z then x (about the bin centre), then shift."""
    E = np.eye(4)
    E[:3, :3] = cv2.Rodrigues(np.array([np.radians(tilt_deg), 0.0, 0.0]))[0] @ cv2.Rodrigues(
        np.array([0.0, 0.0, np.radians(yaw_deg)]))[0]
    E[:3, 3] = shift
    return E


def bin_views(error: np.ndarray, objects=()):
    """(views, backgrounds) of both cameras, camera 1 believing a pose off by `error`."""
    views, bgs = [], []
    for i, T in enumerate(CAMS):
        believed = error @ T if i == 1 else T
        views.append(_with_pose(render(T, WALLS + list(objects), shape=(480, 640), K=K)[0], believed @ np.linalg.inv(T)))
        bgs.append(_with_pose(render(T, WALLS, shape=(480, 640), K=K)[0], believed @ np.linalg.inv(T)))
    return views, bgs



def relative(reg, views):
    """Camera 1's pose relative to camera 0's after the corrections."""
    P = [c @ v.cam_to_world for c, v in zip(reg.corrections, views)]
    return np.linalg.inv(P[0]) @ P[1]


def test_a_miscalibrated_camera_is_registered_to_the_other():
    error = pose_error(shift=(0.02, -0.01, 0.03), yaw_deg=1.0, tilt_deg=1.5)
    views, bgs = bin_views(error)
    reg = register_bin_cameras(bgs, BOUNDS)
    assert reg.ok, reg.failure
    truth = np.linalg.inv(CAMS[0]) @ CAMS[1]
    got = relative(reg, bgs)
    assert np.linalg.norm(got[:3, 3] - truth[:3, 3]) < 0.002
    angle = np.degrees(np.linalg.norm(cv2.Rodrigues(got[:3, :3] @ truth[:3, :3].T)[0]))
    assert angle < 0.2
    assert max(reg.residuals) < 0.001


def test_a_bin_without_walls_is_refused_and_each_camera_levelled_on_its_own(caplog):
    error = pose_error(shift=(0.02, 0.0, 0.03), tilt_deg=1.0)
    views, bgs = [], []
    for i, T in enumerate(CAMS):
        believed = error @ T if i == 1 else T
        bg = render(T, [], shape=(480, 640), K=K)[0]
        bgs.append(_with_pose(bg, believed @ np.linalg.inv(T)))
        views.append(_with_pose(render(T, [Box((-0.03, -0.03, 0.0), (0.03, 0.03, 0.05))], shape=(480, 640), K=K)[0],
                                believed @ np.linalg.inv(T)))
    with caplog.at_level(logging.WARNING, logger="perception.registration"):
        reg = register_bin_cameras(bgs, BOUNDS)
        fused = fuse_heightmap(views, bgs, BOUNDS)
    assert not reg.ok and "camera 1 against camera 0" in reg.failure
    assert sum("not registered" in r.getMessage() for r in caplog.records) == 1  # once per background set
    # The fallback is each camera on its own floor: heights right, x-y as calibrated.
    np.testing.assert_array_equal(fused.height, fuse_heightmap(views, bgs, BOUNDS, register=False).height)
    box = fused.height[68:83, 88:113]  # the 6 cm box at the centre, 2 cells in
    np.testing.assert_allclose(np.median(box), 0.05, atol=0.003)


def test_registration_is_memoised_on_the_backgrounds():
    views, bgs = bin_views(pose_error(shift=(0.01, 0.0, 0.0)))
    first = register_bin_cameras(bgs, BOUNDS)
    assert register_bin_cameras(bgs, BOUNDS) is first
    moved = [bgs[0], _with_pose(bgs[1], pose_error(shift=(0.0, 0.01, 0.0)))]
    again = register_bin_cameras(moved, BOUNDS)
    assert again is not first and again.ok
    # A change off the sampling grid (the normals read it) is not a cache hit either.
    edited = [bgs[0], CameraView(bgs[1].color, bgs[1].depth.copy(), bgs[1].K, bgs[1].cam_to_world)]
    edited[1].depth[1, 1] += 0.001
    assert register_bin_cameras(edited, BOUNDS) is not first
    # The second camera moved by 1 cm in y: its correction takes it back.
    np.testing.assert_allclose(relative(again, moved)[:3, 3], relative(first, bgs)[:3, 3], atol=0.002)


# -------------------------------------------------------------- the real capture


def object_masks(views, bgs, bounds):
    """Each camera's own objects (foreground > 1 cm) and where both cameras observe."""
    maps = [fuse_heightmap([v], [b], bounds, level_floor=False) for v, b in zip(views, bgs)]
    masks = [m.foreground & (m.height > 0.01) for m in maps]
    return masks, maps[0].observed & maps[1].observed


def best_shift(masks, both, reach=20):
    """(IoU, dx, dy): the shift of camera 0's objects (cells) that best overlays camera 1's."""
    def iou(a):
        return (a & masks[1] & both).sum() / ((a | masks[1]) & both).sum()
    return max((iou(np.roll(masks[0], (dy, dx), axis=(0, 1))), dx, dy)
               for dx in range(-reach, reach + 1) for dy in range(-reach, reach + 1))


def test_no_object_appears_twice_in_the_real_two_view_capture(arc_two_view):
    views, bgs, bounds = arc_two_view
    # Each camera levelled on its own floor: camera 0's objects lie 14 cells (2.8 cm) in x
    # and 6 in y from camera 1's, so the fused map holds two flashlights.
    from perception.floor import floor_correction

    levelled = [floor_correction(b, bounds) for b in bgs]
    masks, both = object_masks([_with_pose(v, c) for v, c in zip(views, levelled)],
                               [_with_pose(b, c) for b, c in zip(bgs, levelled)], bounds)
    iou, dx, dy = best_shift(masks, both)
    assert max(abs(dx), abs(dy)) >= 10 and iou > 0.3
    # Registered on the empty bin: the objects coincide (best overlay within 2 cells, 4 mm).
    fixed_views, fixed_bgs, reg = registered_views(views, bgs, bounds)
    assert reg.ok, reg.failure
    masks, both = object_masks(fixed_views, fixed_bgs, bounds)
    iou, dx, dy = best_shift(masks, both)
    assert max(abs(dx), abs(dy)) <= 2
    assert (masks[0] & masks[1] & both).sum() / ((masks[0] | masks[1]) & both).sum() > 0.25
    # ... and still agree on their heights, the floor at z_min.
    for m in (fuse_heightmap([v], [b], bounds, level_floor=False) for v, b in zip(fixed_views, fixed_bgs)):
        assert 0.01 < float(np.median(m.height[m.foreground & (m.height > 0.005)])) < 0.035
