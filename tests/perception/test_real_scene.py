"""perception on the real ARC 2017 two-view bin capture (skipped when the data is absent).

The two cameras' calibrations disagree on the floor by ~8 cm and on x-y by a few cm, so
these tests bound behaviour rather than compare the views exactly.
"""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from perception.floor import corrected_view, estimate_floor_plane, floor_correction
from perception.grasp import grasp_affordance, grasp_proposals
from perception.heightmap import fuse_heightmap
from perception.suction import HEIGHTMAP_VIEW, heightmap_suction, suction_affordance, suction_proposals
from perception.types import PRIMITIVES, CameraView


@pytest.fixture(scope="module")
def fused(arc_two_view):
    views, backgrounds, bounds = arc_two_view
    return fuse_heightmap(views, backgrounds, bounds)


def test_heightmap_has_the_original_grid(fused, arc_two_view):
    _, _, bounds = arc_two_view
    assert fused.height.shape == (200, 300) and fused.color.shape == (200, 300, 3)
    assert fused.resolution == 0.002 and fused.bounds == bounds
    assert fused.height.min() >= 0.0 and fused.height.max() <= bounds.z[1] - bounds.z[0]


def test_floor_is_near_zero_and_mostly_observed(fused):
    assert fused.observed.mean() > 0.7  # two cameras see most of the bin
    floor = fused.observed & ~fused.foreground & ~fused.filled
    assert floor.sum() > 0.5 * fused.height.size  # the background subtraction removed the floor
    assert abs(float(np.median(fused.height[floor]))) < 0.02


def test_objects_stand_above_the_floor(fused):
    objects = fused.foreground & (fused.height > 0.01)
    assert 1000 < objects.sum() < 20000  # whisk, scissors, flashlight, glass: 0.4 - 8 dm^2
    # Nothing in this bin is taller than ~10 cm lying down; levelling keeps the
    # miscalibrated camera from lifting everything by its floor error.
    assert np.percentile(fused.height[fused.foreground], 99) < 0.12
    # Filled cells are exactly the unobserved ones with missing depth, at 3 cm.
    assert not (fused.filled & fused.observed).any()
    np.testing.assert_allclose(fused.height[fused.filled], 0.03)


def test_levelled_cameras_agree_on_object_heights(arc_two_view):
    views, backgrounds, bounds = arc_two_view
    planes = [estimate_floor_plane(bg, bounds) for bg in backgrounds]
    assert all(p is not None for p in planes)
    assert abs(planes[0][2] - planes[1][2]) > 0.05  # the known calibration disagreement
    medians = []
    for view, bg in zip(views, backgrounds):
        hm = fuse_heightmap([view], [bg], bounds)
        assert hm.foreground.sum() > 500
        medians.append(float(np.median(hm.height[hm.foreground])))
    assert abs(medians[0] - medians[1]) < 0.01
    assert all(0.005 < m < 0.05 for m in medians)


@pytest.mark.parametrize("index", [0, 1])
def test_suction_proposals_lie_in_the_bin_on_objects(arc_two_view, fused, index):
    views, backgrounds, bounds = arc_two_view
    view = corrected_view(views[index], floor_correction(backgrounds[index], bounds))
    smap = suction_affordance(view, backgrounds[index])
    assert smap.affordance.shape == (480, 640)
    assert smap.affordance.min() >= 0 and smap.affordance.max() <= 1
    props = suction_proposals(smap, bounds=bounds, view_index=index)
    assert 3 <= len(props) <= 20
    lo, hi = bounds.as_array().T
    for p in props:
        assert (p.position >= lo).all() and (p.position <= hi).all()
        assert 0.0 <= p.score <= 1.0 and p.primitive in PRIMITIVES and p.view == index
        assert abs(np.linalg.norm(p.normal) - 1) < 1e-6
        u, v = p.pixel
        assert 0 <= u < 640 and 0 <= v < 480 and smap.valid[v, u]
    scores = [p.score for p in props]
    assert scores == sorted(scores, reverse=True)
    # The best few are on objects of the fused heightmap (within 1 cm, the cameras'
    # x-y disagreement), not on the bin.
    for p in props[:3]:
        c = int((p.position[0] - bounds.x[0]) / fused.resolution)
        r = int((p.position[1] - bounds.y[0]) / fused.resolution)
        assert fused.foreground[max(r - 5, 0) : r + 6, max(c - 5, 0) : c + 6].any()


def test_raw_view_proposals_respect_bounds_without_correction(arc_two_view):
    views, backgrounds, bounds = arc_two_view
    props = suction_proposals(suction_affordance(views[1], backgrounds[1]), bounds=bounds, view_index=1)
    assert props
    lo, hi = bounds.as_array().T
    assert all((p.position >= lo).all() and (p.position <= hi).all() for p in props)


# ----------------------------------------------------------- against the reference


@pytest.mark.parametrize("options", [{}, {"level_floor": False}, {"fill_requires_color": False}])
def test_fast_fusion_matches_the_plain_reference(arc_two_view, options):
    from perception.reference import fuse_heightmap_reference

    views, backgrounds, bounds = arc_two_view
    fast = fuse_heightmap(views, backgrounds, bounds, **options)
    ref = fuse_heightmap_reference(views, backgrounds, bounds, **options)
    np.testing.assert_allclose(fast.height, ref.height, atol=1e-5)
    for name in ("foreground", "observed", "filled"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name), err_msg=name)
    # Colour: the highest point, the same one up to float32-vs-float64 near-ties.
    assert (fast.color != ref.color).any(axis=2)[fast.observed].mean() < 2e-3


def test_fast_suction_matches_the_plain_reference(arc_two_view):
    from perception.reference import suction_affordance_reference

    views, backgrounds, _ = arc_two_view
    fast = suction_affordance(views[1], backgrounds[1]).affordance
    np.testing.assert_allclose(fast, suction_affordance_reference(views[1], backgrounds[1]), atol=1e-5)


def test_cached_floor_fit_follows_a_changed_background(arc_two_view):
    views, backgrounds, bounds = arc_two_view
    bg = backgrounds[0]
    first = fuse_heightmap(views[:1], [bg], bounds)
    raised = CameraView(bg.color, bg.depth.copy(), bg.K, bg.cam_to_world)
    again = fuse_heightmap(views[:1], [raised], bounds)
    np.testing.assert_array_equal(first.height, again.height)  # same content, same result
    raised.depth[raised.depth > 0] -= 0.01  # in place: the empty bin 1 cm nearer the camera
    moved = fuse_heightmap(views[:1], [raised], bounds)
    assert not np.array_equal(first.height, moved.height)  # the stale correction was not reused
    np.testing.assert_array_equal(fuse_heightmap(views[:1], [bg], bounds).height, first.height)


# ------------------------------------------------------------------- grasps, holes


@pytest.fixture(scope="module")
def real_grasps(fused):
    gmap = grasp_affordance(fused)
    return gmap, grasp_proposals(gmap, max_proposals=20)


def test_grasp_proposals_lie_in_the_bin_on_objects(real_grasps, fused, arc_two_view):
    _, _, bounds = arc_two_view
    gmap, props = real_grasps
    assert len(props) >= 5
    lo, hi = bounds.as_array().T
    for p in props:
        assert (p.position >= lo).all() and (p.position <= hi).all()
        assert 0.03 - 1e-6 <= p.width <= 0.11 + 1e-6 and 0 <= p.angle < np.pi
        assert p.primitive in PRIMITIVES and 0 < p.score <= 1
        col, row = p.pixel
        # The centre is on an object standing >= 2 cm above where the fingers go (within
        # 4 mm: a centre may fall in a gap of the object, such as the glass's dropouts).
        assert gmap.object_height[max(row - 2, 0): row + 3, max(col - 2, 0): col + 3].max() >= 0.02
        assert (fused.foreground | fused.filled)[max(row - 2, 0): row + 3, max(col - 2, 0): col + 3].any()
    scores = [p.score for p in props]
    assert scores == sorted(scores, reverse=True)


def test_heightmap_suction_on_the_real_scene(fused, arc_two_view):
    _, _, bounds = arc_two_view
    smap = heightmap_suction(fused)
    props = suction_proposals(smap, bounds=bounds, view_index=HEIGHTMAP_VIEW)
    assert len(props) >= 3
    for p in props:
        col, row = p.pixel
        assert (fused.foreground | fused.filled)[row, col] and p.view == HEIGHTMAP_VIEW
        assert p.position[2] == pytest.approx(bounds.z[0] + fused.height[row, col], abs=1e-5)


def test_fill_needs_a_colour_change_on_the_real_scene(arc_two_view, fused):
    views, backgrounds, bounds = arc_two_view
    every_dropout = fuse_heightmap(views, backgrounds, bounds, fill_requires_color=False)
    assert every_dropout.filled.sum() > 100  # wall reflections and sensor dropouts
    assert not (fused.filled & ~every_dropout.filled).any()
    assert fused.filled.sum() < 0.5 * every_dropout.filled.sum()


def test_preview_renders_small_images(fused, real_grasps, arc_two_view):
    from perception import preview

    views, backgrounds, bounds = arc_two_view
    gmap, props = real_grasps
    images = dict(preview.render_heightmap(fused))
    images["grasps"] = preview.render_grasps(fused, gmap, props[:10])
    smap = heightmap_suction(fused)
    images["hs"] = preview.render_heightmap_suction(fused, smap, suction_proposals(smap, bounds=bounds))
    for name, img in images.items():
        assert img.shape == (400, 600, 3) and img.dtype == np.uint8, name
        ok, png = cv2.imencode(".png", preview._posterize(img))
        assert ok and png.size < 200_000, name
