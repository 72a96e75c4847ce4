"""perception.grasp on hand-built heightmaps whose grasps are known."""
from __future__ import annotations

import math

import numpy as np
import pytest

from perception.errors import PerceptionInputError
from perception.grasp import GRASP_WIDTHS, N_ROTATIONS, GraspMap, grasp_affordance, grasp_proposals
from perception.types import FLUSH_GRASP, GRASP_DOWN, Bounds, Heightmap

RES = 0.002
ROWS, COLS = 150, 200  # 30 cm x 40 cm
X0, Y0 = 0.5, -0.1  # the map's world origin: nothing may assume 0


def heightmap(height: np.ndarray, filled: np.ndarray | None = None) -> Heightmap:
    h = np.asarray(height, np.float32)
    filled = np.zeros(h.shape, bool) if filled is None else filled
    return Heightmap(
        color=np.zeros(h.shape + (3,), np.uint8), height=h, foreground=(h > 0) & ~filled,
        observed=~filled, filled=filled,
        bounds=Bounds((X0, X0 + h.shape[1] * RES), (Y0, Y0 + h.shape[0] * RES), (0.1, 0.4)), resolution=RES,
    )


def floor() -> np.ndarray:
    return np.zeros((ROWS, COLS), np.float32)


def bar(angle: float, length: float, width: float, height: float, centre=(100.0, 75.0)) -> np.ndarray:
    """A bar whose long axis points along `angle` (world, from +x towards +y)."""
    rows, cols = np.mgrid[0:ROWS, 0:COLS].astype(float)
    dc, dr = cols - centre[0], rows - centre[1]
    along = dc * math.cos(angle) + dr * math.sin(angle)
    across = -dc * math.sin(angle) + dr * math.cos(angle)
    h = floor()
    h[(np.abs(along) < length / RES / 2) & (np.abs(across) < width / RES / 2)] = height
    return h


@pytest.fixture(scope="module")
def narrow_box():
    h = floor()
    h[50:100, 90:110] = 0.05  # 4 cm along x, 10 cm along y, 5 cm tall: centre (col 99.5, row 74.5)
    return heightmap(h)


@pytest.fixture(scope="module")
def narrow_map(narrow_box):
    return grasp_affordance(narrow_box)


def test_grasp_map_layout(narrow_map, narrow_box):
    gm = narrow_map
    assert isinstance(gm, GraspMap) and gm.heightmap is narrow_box
    for a in (gm.confidence, gm.width, gm.flush_confidence, gm.flush_width):
        assert a.shape == (N_ROTATIONS, ROWS, COLS) and a.dtype == np.float32
    np.testing.assert_allclose(np.degrees(gm.angles), np.arange(16) * 22.5)
    assert gm.confidence.min() >= 0 and gm.confidence.max() <= 1
    # Jaws at r and r + 8 are the same grasp.
    np.testing.assert_array_equal(gm.confidence[:8], gm.confidence[8:])
    np.testing.assert_array_equal(gm.width[:8], gm.width[8:])
    # Widths only where valid, and only the openings tried.
    assert ((gm.width > 0) == (gm.confidence > 0)).all()
    used = np.unique(gm.width[gm.width > 0])
    assert all(np.isclose(used[:, None], GRASP_WIDTHS, atol=1e-6).any(axis=1))


def test_box_between_floor_regions_is_grasped_across_its_narrow_side(narrow_map, narrow_box):
    best = grasp_proposals(narrow_map, max_proposals=3)[0]
    assert best.primitive == GRASP_DOWN
    assert best.rotation_index == 0 and best.angle == 0.0  # jaws close along x, across the 4 cm
    assert best.width == pytest.approx(0.05)  # the smallest opening that holds 4 cm
    assert best.score == pytest.approx(0.8, abs=0.01)  # 4 cm of the 5 cm between the fingers
    col, row = best.pixel
    assert abs(col - 99.5) <= 1 and abs(row - 74.5) <= 1  # the middle of the plateau
    x, y, z = best.position
    assert x == pytest.approx(X0 + (col + 0.5) * RES) and y == pytest.approx(Y0 + (row + 0.5) * RES)
    assert z == pytest.approx(0.1 + 0.05)  # bounds.z[0] + the box top
    # Across the long side (10 cm, jaws along y) it fits the 11 cm opening only.
    across = narrow_map.width[4][narrow_map.confidence[4] > 0]
    assert across.size and np.allclose(across, 0.11)


def test_box_wider_than_the_largest_opening_gives_no_grasp_across_that_side():
    h = floor()
    h[50:100, 70:130] = 0.05  # 12 cm along x, 10 cm along y
    gm = grasp_affordance(heightmap(h))
    assert not (gm.confidence[0] > 0).any()  # jaws along x would need 12 cm
    assert (gm.confidence[4] > 0).any()  # along y, 10 cm fits 11 cm
    assert all(p.rotation_index != 0 for p in grasp_proposals(gm, max_proposals=50, min_distance_px=2))


def test_grasp_angle_is_perpendicular_to_a_rotated_bar():
    gm = grasp_affordance(heightmap(bar(math.radians(22.5), 0.16, 0.03, 0.04)))
    best = grasp_proposals(gm, max_proposals=1)[0]
    assert best.rotation_index == 5 and math.degrees(best.angle) == pytest.approx(112.5)
    assert best.width == pytest.approx(0.05)
    assert best.score == pytest.approx(0.6, abs=0.05)  # 3 cm of the 5 cm opening
    assert not (gm.confidence[1] > 0).any()  # along the bar: 16 cm never fits


def test_objects_lower_than_two_centimetres_are_not_grasped():
    h = floor()
    h[50:100, 90:110] = 0.015
    gm = grasp_affordance(heightmap(h))
    assert not gm.confidence.any()
    assert grasp_affordance(heightmap(h), min_hill=0.01).confidence.any()


def test_a_thin_object_lying_flat_is_grasped_with_the_fingers_on_the_floor():
    stick = bar(0.0, 0.07, 0.012, 0.011)  # a pencil: 7 cm long, 1.2 cm wide, 1.1 cm tall, along x
    assert not grasp_affordance(heightmap(stick)).confidence.any()
    gm = grasp_affordance(heightmap(stick), floor_hill=0.008)
    best = grasp_proposals(gm, 1)[0]
    assert best.primitive == GRASP_DOWN and best.width == pytest.approx(0.03)
    assert math.isclose(math.sin(best.angle), 1.0, abs_tol=1e-6)  # across the stick
    assert gm.width[4, 75, 100] == pytest.approx(0.03)
    # only with both fingers on the floor: a 1.5 cm neighbour under the 3 cm grasp's finger rules it out
    stick[np.abs(np.arange(ROWS) - 75 - 14) < 6, 70:130] = 0.015
    crowded = grasp_affordance(heightmap(stick), floor_hill=0.008)
    assert crowded.width[4, 75, 100] != pytest.approx(0.03)
    with pytest.raises(PerceptionInputError, match="floor_hill"):
        grasp_affordance(heightmap(stick), floor_hill=0.001)


def test_longer_finger_footprints_keep_clear_of_a_neighbour_just_past_the_finger_ends():
    h = floor()
    h[65:85, 90:110] = 0.05  # a 4 x 4 cm box, centre (col 99.5, row 74.5)
    h[90:93, 112:126] = 0.05  # a rim just past the 6 cm finger's end, beside the box
    exact = grasp_affordance(heightmap(h))
    longer = grasp_affordance(heightmap(h), finger_width=0.068)
    assert exact.width[0, 74, 99] == pytest.approx(0.05)  # the finger ends short of the rim
    assert longer.width[0, 74, 99] != pytest.approx(0.05)  # 4 mm longer at each end, it would touch it


def test_a_tall_neighbour_under_a_finger_blocks_the_grasp():
    h = floor()
    h[50:100, 90:110] = 0.05
    h[50:100, 114:124] = 0.06  # 8 mm to the right of the box: inside the 5 cm grasp's finger
    gm = grasp_affordance(heightmap(h))
    centre = (0, slice(70, 80), slice(97, 103))
    # The 5 cm opening is blocked; what remains opens around both objects (9 or 11 cm).
    assert (gm.width[centre][gm.confidence[centre] > 0] > 0.08).all()
    # A neighbour that is lower than the box by 2 cm or more does not block it.
    h[50:100, 114:124] = 0.025
    low = grasp_affordance(heightmap(h))
    assert np.allclose(low.width[centre][low.confidence[centre] > 0.75], 0.05)


def test_box_against_a_wall_gives_a_flush_grasp():
    h = floor()
    h[0:20, 80:130] = 0.05  # 4 cm deep from the y_min wall, 10 cm along it
    gm = grasp_affordance(heightmap(h))
    flush = [p for p in grasp_proposals(gm, max_proposals=20, min_distance_px=5) if p.primitive == FLUSH_GRASP]
    assert flush
    best = flush[0]
    assert best.rotation_index == 4 and math.degrees(best.angle) == pytest.approx(90.0)  # across the wall
    assert best.width == pytest.approx(0.05)  # wall to moving finger: holds the 4 cm
    col, row = best.pixel
    assert 85 <= col <= 125 and row == int(round(0.05 / RES)) // 2  # midway between wall and finger
    assert best.score == pytest.approx(0.8, abs=0.03)
    assert best.position[2] == pytest.approx(0.15)
    # No ordinary grasp across the wall: a finger would have to go through it.
    assert not (gm.confidence[4, :, 85:125] > 0).any()
    # The other walls, and boxes far from every wall, have none.
    assert not gm.flush_confidence[:, 30:, :].any()
    far = floor()
    far[60:100, 90:110] = 0.05
    assert not grasp_affordance(heightmap(far)).flush_confidence.any()
    assert not grasp_affordance(heightmap(h), flush=False).flush_confidence.any()


@pytest.mark.parametrize("wall", ["y_max", "x_min", "x_max"])
def test_flush_grasps_on_every_wall(wall):
    h = floor()
    if wall == "y_max":
        h[-20:, 80:130] = 0.05
        expect_r, where = 4, (slice(ROWS - 30, ROWS), slice(None))
    elif wall == "x_min":
        h[40:100, 0:20] = 0.05
        expect_r, where = 0, (slice(None), slice(0, 30))
    else:
        h[40:100, -20:] = 0.05
        expect_r, where = 0, (slice(None), slice(COLS - 30, COLS))
    gm = grasp_affordance(heightmap(h))
    assert (gm.flush_confidence[expect_r][where] > 0).any()
    assert gm.flush_confidence[expect_r].sum() == pytest.approx(gm.flush_confidence[expect_r][where].sum())
    best = [p for p in grasp_proposals(gm, max_proposals=10, min_distance_px=5) if p.primitive == FLUSH_GRASP][0]
    assert best.rotation_index == expect_r and best.width == pytest.approx(0.05)


def test_proposals_are_ordered_spaced_and_well_formed(narrow_box):
    h = narrow_box.height.copy()
    h[20:40, 20:60] = 0.03  # a second, flatter box
    gm = grasp_affordance(heightmap(h))
    props = grasp_proposals(gm, max_proposals=15, min_distance_px=8)
    assert 2 <= len(props) <= 15
    scores = [p.score for p in props]
    assert scores == sorted(scores, reverse=True)
    for i, p in enumerate(props):
        assert 0 <= p.rotation_index < 8 and 0 <= p.angle < math.pi
        assert 0 < p.score <= 1 and 0.03 - 1e-6 <= p.width <= 0.11 + 1e-6
        col, row = p.pixel
        assert 0 <= col < COLS and 0 <= row < ROWS
        for q in props[:i]:
            assert math.hypot(col - q.pixel[0], row - q.pixel[1]) >= 8
    assert {p.primitive for p in props} <= {GRASP_DOWN, FLUSH_GRASP}
    assert grasp_proposals(gm, max_proposals=0) == []
    # min_distance_px=0 ranks every (cell, angle) candidate, e.g. for the metrics.
    everything = grasp_proposals(gm, max_proposals=10**6, min_distance_px=0)
    assert len(everything) == int((gm.confidence[:8] > 0).sum() + (gm.flush_confidence[:8] > 0).sum())
    assert [p.score for p in everything] == sorted((p.score for p in everything), reverse=True)
    assert all(p.score > 0.7 for p in grasp_proposals(gm, min_score=0.7))


def test_grasp_rejects_bad_input(narrow_box, narrow_map):
    with pytest.raises(PerceptionInputError, match="heightmap"):
        grasp_affordance(np.zeros((10, 10)))
    bad = heightmap(floor())
    bad.height[3, 3] = np.nan
    with pytest.raises(PerceptionInputError, match="heightmap.height"):
        grasp_affordance(bad)
    neg = heightmap(floor())
    neg.height[3, 3] = -0.01
    with pytest.raises(PerceptionInputError, match="heightmap.height"):
        grasp_affordance(neg)
    wrong = heightmap(floor())
    wrong.height = wrong.height.astype(np.float64)
    with pytest.raises(PerceptionInputError, match="float32"):
        grasp_affordance(wrong)
    with pytest.raises(PerceptionInputError, match="widths"):
        grasp_affordance(narrow_box, widths=(0.03, -0.05))
    with pytest.raises(PerceptionInputError, match="finger_width"):
        grasp_affordance(narrow_box, finger_width=0.0)
    with pytest.raises(PerceptionInputError, match="gmap"):
        grasp_proposals(narrow_box)
    with pytest.raises(PerceptionInputError, match="min_distance_px"):
        grasp_proposals(narrow_map, min_distance_px=-1)
    with pytest.raises(PerceptionInputError, match="max_proposals"):
        grasp_proposals(narrow_map, max_proposals=-1)


def test_flush_grasps_that_would_sweep_a_neighbour_in_are_dropped():
    from perception.grasp import flush_sweep_clear
    from perception.types import GraspProposal

    height = np.zeros((100, 150), np.float32)
    height[0:10, 60:90] = 0.04  # a block against the y_min wall
    flush = GraspProposal(np.array([0.15, 0.01, 0.04]), math.pi / 2, 0.03, FLUSH_GRASP, 0.8, (75, 7))
    down = GraspProposal(np.array([0.05, 0.1, 0.04]), 0.0, 0.05, GRASP_DOWN, 0.7, (25, 50))
    res = RES
    assert flush_sweep_clear(heightmap(height), [flush, down], 0.11) == [flush, down]  # nothing in the sweep
    near = int(round(0.03 / res))
    height[near + 5: near + 10, 70:80] = 0.05  # a neighbour inside the 11 cm sweep
    assert flush_sweep_clear(heightmap(height), [flush, down], 0.11) == [down]
    assert flush_sweep_clear(heightmap(height), [flush], 0.03 + 4 * res) == [flush]  # a sweep that stops short of it
    with pytest.raises(PerceptionInputError, match="max_opening"):
        flush_sweep_clear(heightmap(height), [flush], 0.0)
    height[near + 5: near + 10, 70:80] = 0.0
    assert flush_sweep_clear(heightmap(height), [flush], 0.11, slot=0.006) == []  # the block touches the wall
    height[0:3, 60:90] = 0.0  # a 6 mm gap between block and wall: room for the finger
    assert flush_sweep_clear(heightmap(height), [flush], 0.11, slot=0.006) == [flush]
