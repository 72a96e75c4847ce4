"""perception.heightmap / perception.floor on exactly rendered synthetic scenes."""
from __future__ import annotations

import numpy as np
import pytest

from perception.errors import PerceptionInputError
from perception.floor import corrected_view, estimate_floor_plane, floor_correction
from perception.heightmap import foreground_mask, fuse_heightmap
from perception.types import Bounds, CameraView
from perception_scenes import FLOOR_RGB, Box, bounds_around, look_at, render, top_down

RES = 0.002
BOUNDS = bounds_around(0.0, 0.0, 0.2, 0.15)  # 200 cols x 150 rows, z in [0, 0.3]
CAM = top_down(0.0, 0.0, 0.5)  # 1.7 mm per pixel on the floor: every cell gets points
BOX = Box(lo=(0.02, -0.04, 0.0), hi=(0.08, 0.03, 0.05), rgb=(30, 60, 220))


def cells(x0, x1, y0, y1, shrink=0):
    """(row slice, col slice) of the cells fully inside [x0, x1] x [y0, y1], shrunk."""
    c0 = int(np.ceil((x0 - BOUNDS.x[0]) / RES - 1e-9)) + shrink
    c1 = int(np.floor((x1 - BOUNDS.x[0]) / RES + 1e-9)) - shrink
    r0 = int(np.ceil((y0 - BOUNDS.y[0]) / RES - 1e-9)) + shrink
    r1 = int(np.floor((y1 - BOUNDS.y[0]) / RES + 1e-9)) - shrink
    return slice(r0, r1), slice(c0, c1)


def box_cells(box, shrink=0):
    return cells(box.lo[0], box.hi[0], box.lo[1], box.hi[1], shrink)


def far_from(box, margin):
    """Mask of cells more than `margin` metres from the box footprint."""
    rows, cols = int(round(0.3 / RES)), int(round(0.4 / RES))
    yc = BOUNDS.y[0] + (np.arange(rows) + 0.5) * RES
    xc = BOUNDS.x[0] + (np.arange(cols) + 0.5) * RES
    far_x = (xc < box.lo[0] - margin) | (xc > box.hi[0] + margin)
    far_y = (yc < box.lo[1] - margin) | (yc > box.hi[1] + margin)
    return far_y[:, None] | far_x[None, :]


@pytest.fixture(scope="module")
def scene():
    view, sid = render(CAM, [BOX])
    bg, _ = render(CAM, [])
    return view, bg, sid


def test_box_on_floor_gives_its_height_in_its_cells(scene):
    view, bg, _ = scene
    hm = fuse_heightmap([view], [bg], BOUNDS, RES)
    assert hm.height.shape == (150, 200) and hm.height.dtype == np.float32
    assert hm.color.shape == (150, 200, 3) and hm.color.dtype == np.uint8
    for m in (hm.foreground, hm.observed, hm.filled):
        assert m.shape == (150, 200) and m.dtype == bool
    inside = box_cells(BOX, shrink=1)
    np.testing.assert_allclose(hm.height[inside], 0.05, atol=1e-3)
    assert hm.foreground[inside].all()
    far = far_from(BOX, 0.02)
    assert (hm.height[far] == 0).all() and not hm.foreground[far].any()
    # The foreground footprint is the box's, to within a cell or so of the edges.
    area = (BOX.hi[0] - BOX.lo[0]) * (BOX.hi[1] - BOX.lo[1]) / RES**2
    assert abs(hm.foreground.sum() - area) < 0.1 * area
    # cell_center of the box's middle cell is on the box top.
    r, c = (0.0 - BOUNDS.y[0]) / RES - 0.5, (0.05 - BOUNDS.x[0]) / RES - 0.5
    np.testing.assert_allclose(hm.cell_center(r, c), [0.05, 0.0, 0.05], atol=2e-3)


def test_colour_is_that_of_the_highest_point(scene):
    view, bg, _ = scene
    hm = fuse_heightmap([view], [bg], BOUNDS, RES)
    assert (hm.color[box_cells(BOX, 1)] == BOX.rgb).all()
    far = far_from(BOX, 0.02) & hm.observed
    assert (hm.color[far] == FLOOR_RGB).all()


def test_colour_comes_from_the_highest_point_across_views(scene):
    view, bg, _ = scene
    # A second, registered capture of the bare floor: its floor points share the box's
    # cells but are lower, so they must not win the colour, in either view order.
    other = look_at((0.1, 0.05, 0.6), (0.0, 0.0, 0.0))
    floor_view, _ = render(other, [])
    for views, bgs in (([view, floor_view], [bg, floor_view]), ([floor_view, view], [floor_view, bg])):
        hm = fuse_heightmap(views, bgs, BOUNDS, RES)
        assert (hm.color[box_cells(BOX, 1)] == BOX.rgb).all()
        np.testing.assert_allclose(hm.height[box_cells(BOX, 1)], 0.05, atol=1e-3)


def test_floor_hidden_behind_the_box_is_unobserved_not_filled(scene):
    view, bg, _ = scene
    hm = fuse_heightmap([view], [bg], BOUNDS, RES)
    # From (0, 0, 0.5) the box top edge x = 0.08 at z = 0.05 hides the floor up to
    # x = 0.08 * 0.5 / 0.45 = 0.0889: a shadow about 4 cells wide.
    shadow = cells(0.081, 0.088, -0.03, 0.02)
    assert not hm.observed[shadow].any()
    assert not hm.filled[shadow].any()  # depth was not missing, the floor was occluded
    assert hm.observed[far_from(BOX, 0.02)].all()


def test_two_views_fuse_by_maximum_and_see_round_the_box():
    box = Box(lo=(-0.03, -0.03, 0.0), hi=(0.03, 0.03, 0.06))
    cams = [look_at((-0.25, 0.0, 0.45), (0.0, 0.0, 0.0)), look_at((0.25, 0.0, 0.45), (0.0, 0.0, 0.0))]
    views = [render(T, [box])[0] for T in cams]
    bgs = [render(T, [])[0] for T in cams]
    both = fuse_heightmap(views, bgs, BOUNDS, RES)
    single = [fuse_heightmap([v], [b], BOUNDS, RES) for v, b in zip(views, bgs)]
    np.testing.assert_array_equal(both.height, np.maximum(single[0].height, single[1].height))
    np.testing.assert_array_equal(both.observed, single[0].observed | single[1].observed)
    np.testing.assert_array_equal(both.foreground, single[0].foreground | single[1].foreground)
    np.testing.assert_allclose(both.height[box_cells(box, 1)], 0.06, atol=1.5e-3)
    # Each camera's shadow is seen by the other one.
    left_shadow, right_shadow = cells(-0.06, -0.035, -0.02, 0.02), cells(0.035, 0.06, -0.02, 0.02)
    assert not single[0].observed[right_shadow].any() and not single[1].observed[left_shadow].any()
    assert both.observed[left_shadow].all() and both.observed[right_shadow].all()


def with_pose(view: CameraView, T: np.ndarray) -> CameraView:
    return CameraView(view.color, view.depth, view.K, T)


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    R = np.eye(4)
    R[1:3, 1:3] = [[c, -s], [s, c]]
    return R


def test_floor_levelling_undoes_a_miscalibrated_camera(scene):
    view, bg, _ = scene
    # The camera believes it is 3 cm higher and tilted by 2 degrees: its floor is off.
    wrong = rot_x(np.radians(2.0)) @ CAM
    wrong[2, 3] += 0.03
    v_bad, bg_bad = with_pose(view, wrong), with_pose(bg, wrong)
    plane = estimate_floor_plane(bg_bad, BOUNDS)
    assert plane is not None and abs(plane[2] - 0.03) < 0.005 and abs(plane[1]) > 0.02
    raw = fuse_heightmap([v_bad], [bg_bad], BOUNDS, RES, level_floor=False)
    levelled = fuse_heightmap([v_bad], [bg_bad], BOUNDS, RES)
    inside = box_cells(BOX, shrink=3)
    assert abs(float(np.median(raw.height[inside])) - 0.05) > 0.02  # biased without levelling
    np.testing.assert_allclose(levelled.height[inside], 0.05, atol=3e-3)
    # The correction is rigid and puts the background floor back at z_min.
    C = floor_correction(bg_bad, BOUNDS)
    fixed = estimate_floor_plane(corrected_view(bg_bad, C), BOUNDS)
    np.testing.assert_allclose(fixed, 0.0, atol=1e-3)


def test_floor_plane_fit_ignores_clutter_on_the_floor():
    # A 2 cm slab covering part of the central region passes the initial 3 cm gate;
    # the trimmed least-squares rounds must still find the bare floor.
    slab = Box(lo=(-0.1, -0.08, 0.0), hi=(0.02, 0.0, 0.02))
    cluttered, _ = render(CAM, [slab])
    plane = estimate_floor_plane(cluttered, BOUNDS)
    np.testing.assert_allclose(plane, 0.0, atol=5e-4)
    assert estimate_floor_plane(render(CAM, [], floor_z=None)[0], BOUNDS) is None  # no floor at all


def test_points_below_the_floor_are_not_foreground(scene):
    view, bg, sid = scene
    pit = view.depth.copy()
    pit[sid == 0] += 0.03  # the floor around the box sank 3 cm: differs, but lies below z_min
    sunk = CameraView(view.color, pit, view.K, view.cam_to_world)
    hm = fuse_heightmap([sunk], [bg], BOUNDS, RES, level_floor=False)
    assert not hm.foreground[far_from(BOX, 0.02)].any()
    assert hm.foreground[box_cells(BOX, 1)].all()


def test_without_background_points_above_the_margin_are_foreground():
    thin = Box(lo=(-0.15, -0.1, 0.0), hi=(-0.1, -0.05, 0.005))  # 5 mm: under the 1 cm margin
    view, _ = render(CAM, [BOX, thin])
    hm = fuse_heightmap([view], None, BOUNDS, RES)
    np.testing.assert_allclose(hm.height[box_cells(BOX, 1)], 0.05, atol=1e-3)
    assert hm.foreground[box_cells(BOX, 1)].all()
    assert not hm.foreground[box_cells(thin)].any() and (hm.height[box_cells(thin)] == 0).all()
    assert not hm.filled.any()  # nothing to fill from without a background


def test_missing_depth_is_filled_at_three_centimetres():
    glass = Box(lo=(-0.12, -0.05, 0.0), hi=(-0.06, 0.01, 0.08))
    view, sid = render(CAM, [glass])
    bg, _ = render(CAM, [])
    seen_through = view.depth.copy()
    seen_through[sid == 1] = 0.0  # a transparent object: the sensor gets no reading
    clear = CameraView(view.color, seen_through, view.K, view.cam_to_world)
    hm = fuse_heightmap([clear], [bg], BOUNDS, RES)
    under = box_cells(glass, shrink=6)  # away from the part of the floor seen around it
    assert hm.filled[under].all() and not hm.observed[under].any()
    np.testing.assert_allclose(hm.height[under], 0.03)
    np.testing.assert_allclose(fuse_heightmap([clear], [bg], BOUNDS, RES, fill_missing_height=0.05).height[under], 0.05)
    assert not (hm.filled & hm.observed).any()


def test_without_background_floor_dropouts_fill_where_the_rays_meet_the_floor():
    """No empty-bin capture: the bin's floor stands in for it. A clear object's missing
    depth is filled at 3 cm under it (where the rays would have met the floor), only with
    floor_dropouts, and not where the camera saw the floor."""
    glass = Box(lo=(-0.12, -0.05, 0.0), hi=(-0.06, 0.01, 0.08))
    view, sid = render(CAM, [glass])
    seen_through = view.depth.copy()
    seen_through[sid == 1] = 0.0
    clear = CameraView(view.color, seen_through, view.K, view.cam_to_world)
    assert not fuse_heightmap([clear], None, BOUNDS, RES).filled.any()
    hm = fuse_heightmap([clear], None, BOUNDS, RES, floor_dropouts=True)
    under = box_cells(glass, shrink=6)
    assert hm.filled[under].all()
    np.testing.assert_allclose(hm.height[under], 0.03)
    assert not hm.filled[far_from(glass, 0.12)].any() and not (hm.filled & hm.observed).any()
    blob = int(hm.filled.sum())  # filled blobs under min_filled_cells are not filled; the views' blobs stay
    fewer = fuse_heightmap([clear], None, BOUNDS, RES, floor_dropouts=True, min_filled_cells=blob + 1)
    assert not fewer.filled.any() and (fewer.foreground == hm.foreground).all()
    with pytest.raises(PerceptionInputError, match="min_filled_cells"):
        fuse_heightmap([clear], None, BOUNDS, RES, floor_dropouts=True, min_filled_cells=-1)


def test_missing_depth_needs_a_colour_change_to_be_filled():
    view, _ = render(CAM, [])
    bg, _ = render(CAM, [])
    dropout = view.depth.copy()
    dropout[100:140, 60:100] = 0.0  # a sensor dropout on the bare floor: floor colour
    a = CameraView(view.color, dropout, view.K, view.cam_to_world)
    assert not fuse_heightmap([a], [bg], BOUNDS, RES).filled.any()  # noise, not an object
    everything = fuse_heightmap([a], [bg], BOUNDS, RES, fill_requires_color=False)
    assert everything.filled.sum() > 1000
    np.testing.assert_allclose(everything.height[everything.filled], 0.03)


def test_missing_depth_seen_by_another_view_is_not_filled():
    view, _ = render(CAM, [])
    bg, _ = render(CAM, [])
    dropout = view.depth.copy()
    dropout[100:140, 60:100] = 0.0  # a dark object without depth in view A
    color = view.color.copy()
    color[100:140, 60:100] = (20, 20, 20)
    a = CameraView(color, dropout, view.K, view.cam_to_world)
    alone = fuse_heightmap([a], [bg], BOUNDS, RES)
    assert alone.filled.sum() > 100
    other = look_at((0.1, 0.1, 0.6), (0.0, 0.0, 0.0))
    b, _ = render(other, [])
    b_bg, _ = render(other, [])
    both = fuse_heightmap([a, b], [bg, b_bg], BOUNDS, RES)
    assert not both.filled[alone.filled].any()  # view B observed that floor
    assert (both.height == 0).all()


def test_blobs_smaller_than_min_cells_are_dropped():
    speck = Box(lo=(-0.15, -0.12, 0.0), hi=(-0.14, -0.11, 0.03))  # 5 x 5 = 25 cells
    chip = Box(lo=(-0.15, 0.05, 0.0), hi=(-0.13, 0.07, 0.03))  # 10 x 10 = 100 cells
    view, _ = render(CAM, [speck, chip])
    bg, _ = render(CAM, [])
    hm = fuse_heightmap([view], [bg], BOUNDS, RES)
    assert not hm.foreground[box_cells(speck)].any() and (hm.height[box_cells(speck)] == 0).all()
    assert hm.foreground[box_cells(chip, 1)].all()
    keep_all = fuse_heightmap([view], [bg], BOUNDS, RES, min_blob_cells=0)
    assert keep_all.foreground[box_cells(speck, 1)].all()


def test_heights_are_clipped_to_the_bounds():
    tall = Box(lo=(0.02, -0.04, 0.0), hi=(0.08, 0.03, 0.15))
    view, _ = render(CAM, [tall])
    bg, _ = render(CAM, [])
    low = Bounds(x=BOUNDS.x, y=BOUNDS.y, z=(0.0, 0.1))
    hm = fuse_heightmap([view], [bg], low, RES)
    assert hm.height.max() == pytest.approx(0.1)
    assert hm.height.min() >= 0.0


def view_from(color, depth):
    K = np.array([[100.0, 0, 2], [0, 100.0, 1], [0, 0, 1]])
    return CameraView(np.asarray(color, np.uint8), np.asarray(depth, np.float32), K, np.eye(4))


def test_foreground_mask_implements_the_exact_arc_rule():
    bg_color = np.full((1, 6, 3), 100, np.uint8)
    color = bg_color.copy()
    color[0, 1, 2] = 100 + 76  # 76 / 255 = 0.298 < 0.3 on one channel: background
    color[0, 2, 0] = 100 - 77  # 77 / 255 = 0.302 >= 0.3 on one channel: foreground
    color[0, 3] = 100 + 70  # every channel just under the threshold: background
    bg_depth = np.array([[1.0, 1.0, 1.0, 1.0, 0.0, 1.0]])
    depth = np.array([[1.0, 1.0, 1.0, 1.0, 0.5, 1.0]])
    m = foreground_mask(view_from(color, depth), view_from(bg_color, bg_depth))
    assert m.tolist() == [[False, False, True, False, False, False]]
    depth2 = np.array([[1.019, 0.97, 1.0, 1.0, 0.5, 0.0]])  # 1.9 cm: no; 3 cm: yes; lost depth: yes
    m2 = foreground_mask(view_from(bg_color, depth2), view_from(bg_color, bg_depth))
    assert m2.tolist() == [[False, True, False, False, False, True]]


def test_fusion_rejects_bad_input(scene):
    view, bg, _ = scene
    with pytest.raises(PerceptionInputError, match="views"):
        fuse_heightmap([], None, BOUNDS)
    with pytest.raises(PerceptionInputError, match="backgrounds"):
        fuse_heightmap([view, view], [bg], BOUNDS)
    with pytest.raises(PerceptionInputError, match="resolution"):
        fuse_heightmap([view], [bg], BOUNDS, resolution=0.0)
    with pytest.raises(PerceptionInputError, match="min_blob_cells"):
        fuse_heightmap([view], [bg], BOUNDS, min_blob_cells=-1)
    with pytest.raises(PerceptionInputError, match="bounds"):
        fuse_heightmap([view], [bg], Bounds(x=(0.2, -0.2), y=(-0.1, 0.1), z=(0, 0.3)))
    small = CameraView(bg.color[:10], bg.depth[:10], bg.K, bg.cam_to_world)
    with pytest.raises(PerceptionInputError, match="backgrounds\\[0\\]"):
        fuse_heightmap([view], [small], BOUNDS)
    nan_depth = view.depth.copy()
    nan_depth[0, 0] = np.nan
    with pytest.raises(PerceptionInputError, match="views\\[0\\].depth"):
        fuse_heightmap([CameraView(view.color, nan_depth, view.K, view.cam_to_world)], [bg], BOUNDS)
    sheared = view.cam_to_world.copy()
    sheared[0, 1] = 0.2
    with pytest.raises(PerceptionInputError, match="cam_to_world"):
        fuse_heightmap([CameraView(view.color, view.depth, view.K, sheared)], [bg], BOUNDS)


def test_fast_fusion_matches_the_plain_reference_on_synthetic_views():
    from perception.reference import fuse_heightmap_reference

    # Faces off the cell boundaries (a face exactly on one is binned by rounding).
    box = Box(lo=(-0.0307, -0.0293, 0.0), hi=(0.0293, 0.0307, 0.06), rgb=(20, 200, 20))
    glass = Box(lo=(-0.1507, 0.0407, 0.0), hi=(-0.0893, 0.1007, 0.05), rgb=(230, 230, 230))
    cams = [look_at((-0.25, 0.02, 0.45), (0.0, 0.0, 0.0)), look_at((0.25, -0.03, 0.5), (0.0, 0.0, 0.0))]
    views, bgs = [], []
    for i, T in enumerate(cams):
        v, sid = render(T, [box, glass])
        d = v.depth.copy()
        d[sid == 2] = 0.0  # the glass has no depth
        wrong = rot_x(np.radians(1.5 * i)) @ T  # the second camera is miscalibrated
        wrong[2, 3] += 0.02 * i
        views.append(with_pose(CameraView(v.color, d, v.K, T), wrong))
        bgs.append(with_pose(render(T, [])[0], wrong))
    for options in ({}, {"level_floor": False}, {"fill_requires_color": False}):
        fast = fuse_heightmap(views, bgs, BOUNDS, RES, **options)
        ref = fuse_heightmap_reference(views, bgs, BOUNDS, RES, **options)
        assert fast.filled.any() and fast.foreground.any()
        # Equal but for the odd point within float32 rounding of a cell boundary.
        assert (np.abs(fast.height - ref.height) > 1e-5).mean() < 1e-3, options
        for name in ("foreground", "observed", "filled"):
            assert (getattr(fast, name) != getattr(ref, name)).mean() < 1e-3, (name, options)
        assert (fast.color != ref.color).any(axis=2)[fast.observed].mean() < 2e-3
    no_bg = fuse_heightmap(views, None, BOUNDS, RES)
    ref = fuse_heightmap_reference(views, None, BOUNDS, RES)
    assert (np.abs(no_bg.height - ref.height) > 1e-5).mean() < 1e-3
    assert (no_bg.foreground != ref.foreground).mean() < 1e-3


def test_results_do_not_share_memory_with_later_calls(scene):
    view, bg, _ = scene
    first = fuse_heightmap([view], [bg], BOUNDS, RES)
    saved = {k: getattr(first, k).copy() for k in ("color", "height", "foreground", "observed", "filled")}
    other, _ = render(look_at((0.1, 0.05, 0.6), (0.0, 0.0, 0.0)), [Box(lo=(-0.1, -0.1, 0), hi=(0.0, 0.0, 0.1))])
    fuse_heightmap([other], None, BOUNDS, RES)
    for k, v in saved.items():
        np.testing.assert_array_equal(getattr(first, k), v, err_msg=k)


def test_a_camera_kilometres_up_keeps_the_colour_key_in_range():
    K = np.array([[300.0, 0, 15.5], [0, 300.0, 11.5], [0, 0, 1]])
    depth = np.full((24, 32), 50.0, np.float32)  # a plane 50 m below a camera 3 km up
    T = top_down(0.0, 0.0, 3000.0)
    view = CameraView(np.full((24, 32, 3), 90, np.uint8), depth, K, T)
    big = Bounds(x=(-8.0, 8.0), y=(-6.0, 6.0), z=(0.0, 0.3))
    hm = fuse_heightmap([view], None, big, resolution=0.5, min_blob_cells=0)
    assert hm.observed.any()
    np.testing.assert_allclose(hm.height[hm.observed], 0.3)  # 2950 m above the floor, clipped
    assert (hm.color[hm.observed] == 90).all()


def _fuse_in_child(args):
    views, bgs = args
    return float(fuse_heightmap(views, bgs, BOUNDS, RES, threads=2).height.sum())


def test_threads_do_not_change_the_result_and_survive_a_fork():
    import multiprocessing

    box = Box(lo=(-0.0307, -0.0293, 0.0), hi=(0.0293, 0.0307, 0.06))
    cams = [look_at((-0.25, 0.02, 0.45), (0.0, 0.0, 0.0)), look_at((0.25, -0.03, 0.5), (0.0, 0.0, 0.0))]
    views = [render(T, [box])[0] for T in cams]
    bgs = [render(T, [])[0] for T in cams]
    one = fuse_heightmap(views, bgs, BOUNDS, RES, threads=1)
    two = fuse_heightmap(views, bgs, BOUNDS, RES, threads=2)  # the pool now exists in this process
    for name in ("color", "height", "foreground", "observed", "filled"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name), err_msg=name)
    with multiprocessing.get_context("fork").Pool(1) as pool:  # a forked child has no pool threads
        child = pool.apply_async(_fuse_in_child, ((views, bgs),)).get(timeout=60)
    assert child == pytest.approx(float(two.height.sum()))
    with pytest.raises(PerceptionInputError, match="threads"):
        fuse_heightmap(views, bgs, BOUNDS, RES, threads=0)


def test_band_size_does_not_change_the_result(monkeypatch):
    """The fusion walks each image in bands of rows; where the bands end (one-row bands,
    a last shorter band: 240 rows in bands of 7, one band for all) must not change any
    output."""
    import perception.heightmap as heightmap

    box = Box(lo=(-0.0307, -0.0293, 0.0), hi=(0.0293, 0.0307, 0.06))
    glass = Box(lo=(-0.1507, 0.0407, 0.0), hi=(-0.0893, 0.1007, 0.05), rgb=(230, 230, 230))
    cams = [look_at((-0.25, 0.02, 0.45), (0.0, 0.0, 0.0)), look_at((0.25, -0.03, 0.5), (0.0, 0.0, 0.0))]
    views, bgs = [], []
    for T in cams:
        v, sid = render(T, [box, glass])
        d = v.depth.copy()
        d[sid == 2] = 0.0  # a glass without depth: filled cells too
        views.append(CameraView(v.color, d, v.K, T))
        bgs.append(render(T, [])[0])
    for options in ({}, {"fill_requires_color": False}, {"level_floor": False}):
        runs = []
        for rows in (heightmap._BAND_ROWS, 1, 7, 1000):
            monkeypatch.setattr(heightmap, "_BAND_ROWS", rows)
            runs.append(fuse_heightmap(views, bgs, BOUNDS, RES, **options))
        assert runs[0].filled.any() and runs[0].foreground.any()
        for other in runs[1:]:
            for name in ("color", "height", "foreground", "observed", "filled"):
                np.testing.assert_array_equal(getattr(other, name), getattr(runs[0], name), err_msg=name)


@pytest.mark.parametrize("specks", [100, 300])  # labels that fit in 8 bits, and more than 256
def test_blob_filter_keeps_exactly_the_large_components(specks):
    from perception.heightmap import _drop_small_blobs

    mask = np.zeros((150, 200), bool)
    rows, cols = np.divmod(np.arange(specks), 60)
    mask[3 * rows, 3 * cols] = True  # isolated single cells (3 apart) in the top rows
    mask[100:110, 100:110] = True  # and one 100-cell blob
    expected = np.zeros_like(mask)
    expected[100:110, 100:110] = True
    np.testing.assert_array_equal(_drop_small_blobs(mask, 50), expected)
    np.testing.assert_array_equal(_drop_small_blobs(mask, 1), mask)
