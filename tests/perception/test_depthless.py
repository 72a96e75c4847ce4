"""Objects without depth (transparent, black) still get suction and grasp proposals.

The sensor returns no depth on the object, so no camera view has a 3-D point to suck on;
the heightmap fills the hole at 3 cm (its colour differs from the empty bin), and the
heightmap suction baseline and the grasp baseline both work on the filled cells.
"""
from __future__ import annotations

import numpy as np
import pytest

from perception.grasp import grasp_affordance, grasp_proposals
from perception.heightmap import fuse_heightmap
from perception.suction import HEIGHTMAP_VIEW, heightmap_suction, suction_affordance, suction_proposals
from perception.types import GRASP_DOWN, SUCTION_DOWN, CameraView
from perception_scenes import Box, bounds_around, render, top_down

RES = 0.002
BOUNDS = bounds_around(0.0, 0.0, 0.2, 0.15)
CAM = top_down(0.0, 0.0, 0.5)
GLASS = Box(lo=(-0.10, -0.04, 0.0), hi=(-0.05, 0.04, 0.06), rgb=(210, 210, 230))  # 5 x 8 cm


def in_footprint(x, y, box, margin=0.0):
    return box.lo[0] - margin <= x <= box.hi[0] + margin and box.lo[1] - margin <= y <= box.hi[1] + margin


@pytest.fixture(scope="module")
def glass_scene():
    view, sid = render(CAM, [GLASS])
    bg, _ = render(CAM, [])
    depth = view.depth.copy()
    depth[sid == 1] = 0.0  # transparent: no reading on the object
    clear = CameraView(view.color, depth, view.K, view.cam_to_world)
    return clear, bg, fuse_heightmap([clear], [bg], BOUNDS, RES)


def test_the_hole_is_filled_at_three_centimetres(glass_scene):
    _, _, hm = glass_scene
    r0, r1 = int((GLASS.lo[1] - BOUNDS.y[0]) / RES), int((GLASS.hi[1] - BOUNDS.y[0]) / RES)
    c0, c1 = int((GLASS.lo[0] - BOUNDS.x[0]) / RES), int((GLASS.hi[0] - BOUNDS.x[0]) / RES)
    assert hm.filled[r0 + 1:r1 - 1, c0 + 1:c1 - 1].all()  # edge cells also see floor
    np.testing.assert_allclose(hm.height[hm.filled], 0.03)
    assert not hm.foreground[hm.filled].any()
    # The same hole over an unchanged colour (a dropout on the floor) is not an object.
    view, bg, _ = glass_scene
    same_colour = CameraView(bg.color, view.depth, view.K, view.cam_to_world)
    assert not fuse_heightmap([same_colour], [bg], BOUNDS, RES).filled.any()


def test_no_camera_view_can_propose_suction_on_it(glass_scene):
    view, bg, _ = glass_scene
    smap = suction_affordance(view, bg)
    assert not smap.valid[view.depth == 0].any()


def test_heightmap_suction_proposes_on_the_filled_object(glass_scene):
    _, _, hm = glass_scene
    smap = heightmap_suction(hm)
    assert smap.affordance.shape == hm.height.shape and smap.valid.shape == hm.height.shape
    props = suction_proposals(smap, max_proposals=5, min_distance_px=10, bounds=BOUNDS, view_index=HEIGHTMAP_VIEW)
    assert props
    best = props[0]
    assert best.view == HEIGHTMAP_VIEW and best.primitive == SUCTION_DOWN
    assert in_footprint(best.position[0], best.position[1], GLASS)
    assert best.position[2] == pytest.approx(BOUNDS.z[0] + 0.03, abs=1e-6)
    np.testing.assert_allclose(best.normal, [0.0, 0.0, 1.0], atol=1e-6)
    col, row = best.pixel
    assert hm.filled[row, col]


def test_grasps_are_proposed_on_the_filled_object(glass_scene):
    _, _, hm = glass_scene
    gm = grasp_affordance(hm)
    props = grasp_proposals(gm, max_proposals=5)
    assert props
    best = props[0]
    assert best.primitive == GRASP_DOWN
    assert in_footprint(best.position[0], best.position[1], GLASS)
    # The filled footprint is the glass seen in perspective (~5.7 x 9 cm): held across one
    # of its sides, jaws along x or y, with the opening just above that side.
    assert best.rotation_index in (0, 4) and best.score > 0.7
    assert best.width == pytest.approx(0.07 if best.rotation_index == 0 else 0.09)
    assert best.position[2] == pytest.approx(BOUNDS.z[0] + 0.03, abs=1e-6)


def test_heightmap_suction_on_a_solid_box_prefers_its_flat_top():
    box = Box(lo=(0.0, -0.05, 0.0), hi=(0.1, 0.05, 0.04))
    view, _ = render(CAM, [box])
    bg, _ = render(CAM, [])
    hm = fuse_heightmap([view], [bg], BOUNDS, RES)
    smap = heightmap_suction(hm)
    top = hm.foreground & (np.abs(hm.height - 0.04) < 2e-3)
    ok = smap.valid & top
    np.testing.assert_allclose(smap.normals_world[ok], np.tile([0.0, 0.0, 1.0], (ok.sum(), 1)), atol=1e-4)
    centre = smap.affordance[int((0.0 - BOUNDS.y[0]) / RES), int((0.05 - BOUNDS.x[0]) / RES)]
    rim = smap.affordance[int((0.0 - BOUNDS.y[0]) / RES), int((0.002 - BOUNDS.x[0]) / RES)]
    assert centre > 0.9 and rim < centre
    assert not smap.valid[~(hm.foreground | hm.filled)].any()
    best = suction_proposals(smap, max_proposals=1, bounds=BOUNDS, view_index=HEIGHTMAP_VIEW)[0]
    assert in_footprint(best.position[0], best.position[1], box, margin=-0.02)
    assert best.position[2] == pytest.approx(0.04, abs=2e-3)
