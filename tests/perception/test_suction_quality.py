"""perception.suction_quality on exactly rendered synthetic scenes (floor + boxes)."""
from __future__ import annotations

import numpy as np
import pytest

from perception.errors import PerceptionInputError
from perception.geometry import backproject, transform_points
from perception.suction_quality import seal_checks, seal_quality
from perception.types import SUCTION_DOWN, CameraView, SuctionProposal
from perception_scenes import Box, look_at, render, top_down

UP = np.array([0.0, 0.0, 1.0])
# A 10 x 10 cm box, 5 cm tall, under a camera 0.5 m above it (1.5 mm per pixel on its top).
BOX = Box(lo=(-0.05, -0.05, 0.0), hi=(0.05, 0.05, 0.05))
CAMERA = top_down(0.0, 0.0, 0.55)


def proposal_at(view: CameraView, x: float, y: float, normal=UP, score: float = 0.5) -> SuctionProposal:
    """The view's surface point nearest to world (x, y), as a proposal with `normal`."""
    pts = transform_points(backproject(view.depth, view.K), view.cam_to_world)
    d2 = (pts[..., 0] - x) ** 2 + (pts[..., 1] - y) ** 2
    d2[~np.isfinite(d2)] = np.inf
    v, u = np.unravel_index(int(np.argmin(d2)), d2.shape)
    return SuctionProposal(position=pts[v, u].astype(float), normal=np.asarray(normal, float), primitive=SUCTION_DOWN,
                           score=score, pixel=(int(u), int(v)))


def object_mask(view: CameraView, floor_margin: float = 0.006) -> np.ndarray:
    pts = transform_points(backproject(view.depth, view.K), view.cam_to_world)
    with np.errstate(invalid="ignore"):
        return pts[..., 2] > floor_margin


@pytest.fixture(scope="module")
def box_view() -> CameraView:
    return render(CAMERA, [BOX])[0]


def test_flat_box_top_centre_kept_edge_scored_down(box_view):
    centre, edge = proposal_at(box_view, 0.0, 0.0), proposal_at(box_view, 0.044, 0.0)
    checks = seal_checks(box_view, [centre, edge], object_mask(box_view))
    assert checks[0].accepted and checks[0].reason == "ok"
    assert checks[0].coverage == 1.0 and checks[0].deviation < 1e-4 and checks[0].angle < 1e-3
    assert checks[0].lever < 0.003 and checks[0].quality > 0.95
    # 6 mm from the edge the 12 mm lip hangs over it: the ring sees the floor 5 cm below
    assert not checks[1].accepted and checks[1].reason == "coverage" and checks[1].coverage < 0.8
    out = seal_quality(box_view, [edge, centre], object_mask(box_view))
    assert len(out) == 1 and out[0].pixel == centre.pixel and out[0].score > 0.7
    kept = seal_quality(box_view, [edge, centre], object_mask(box_view), keep_rejected=True)
    assert [q.pixel for q in kept] == [centre.pixel, edge.pixel] and kept[1].score < 0.05


def test_torque_prefers_the_centre_of_a_long_object():
    bar = Box(lo=(-0.12, -0.03, 0.0), hi=(0.12, 0.03, 0.04))
    view = render(CAMERA, [bar])[0]
    props = [proposal_at(view, 0.09, 0.0), proposal_at(view, 0.0, 0.0)]
    checks = seal_checks(view, props, object_mask(view))
    assert all(c.accepted for c in checks)
    assert checks[0].lever == pytest.approx(0.09, abs=0.005) and checks[1].lever < 0.005
    assert checks[0].quality < checks[1].quality
    assert [q.pixel for q in seal_quality(view, props, object_mask(view))] == [props[1].pixel, props[0].pixel]
    # without a mask there is no segment: no torque term
    assert seal_checks(view, props)[0].lever == 0.0


LOW = Box(lo=(-0.06, -0.05, 0.0), hi=(0.04, 0.05, 0.03))
TALL = Box(lo=(0.045, -0.05, 0.0), hi=(0.10, 0.05, 0.15))  # 5 mm beside LOW, 12 cm taller


def test_tall_neighbour_inside_the_corridor_blocks():
    view = render(CAMERA, [LOW, TALL])[0]
    near, far = proposal_at(view, 0.02, 0.0), proposal_at(view, -0.03, 0.0)
    # the lip (12 mm + 3 mm margin) rests on LOW, TALL stands 25 mm from the spot's axis
    assert seal_checks(view, [near], object_mask(view))[0].accepted  # outside a 16 mm tool
    checks = seal_checks(view, [near, far], object_mask(view), tool_radius=0.03)
    assert checks[0].coverage == 1.0 and checks[0].blocking_points > 0 and checks[0].reason == "blocked"
    assert checks[1].accepted and checks[1].blocking_points == 0


def test_overhang_above_the_spot_blocks():
    shelf = Box(lo=(0.02, -0.05, 0.08), hi=(0.10, 0.05, 0.09))  # floats 5 cm above LOW
    view = render(CAMERA, [LOW, shelf])[0]
    under = proposal_at(view, 0.0, 0.0)  # the shelf's edge 20 mm away: outside the lip, inside a 25 mm tool
    clear = proposal_at(view, -0.04, 0.0)
    checks = seal_checks(view, [under, clear], object_mask(view), tool_radius=0.025)
    assert checks[0].coverage == 1.0  # the lip itself would seal...
    assert not checks[0].accepted and checks[0].reason == "blocked"  # ...but the shelf is hit first
    assert checks[1].accepted


def test_corridor_seen_by_another_view_blocks():
    """What one camera misses (here: a neighbour absent from its render) another sees."""
    main = render(CAMERA, [LOW])[0]
    other = render(look_at((-0.3, 0.0, 0.5), (0.0, 0.0, 0.0)), [LOW, TALL])[0]
    spot = proposal_at(main, 0.02, 0.0)
    alone = seal_checks(main, [spot], object_mask(main), tool_radius=0.03)[0]
    both = seal_checks(main, [spot], object_mask(main), context_views=[other], tool_radius=0.03)[0]
    assert alone.accepted and alone.blocking_points == 0
    assert both.blocking_points > 0 and both.reason == "blocked"


def test_pit_inside_a_mug_like_ring_of_walls():
    inner, outer, h = 0.023, 0.033, 0.10
    walls = [Box(lo=(-outer, -outer, 0.0), hi=(outer, -inner, h)), Box(lo=(-outer, inner, 0.0), hi=(outer, outer, h)),
             Box(lo=(-outer, -inner, 0.0), hi=(-inner, inner, h)), Box(lo=(inner, -inner, 0.0), hi=(outer, inner, h))]
    bottom = Box(lo=(-inner, -inner, 0.0), hi=(inner, inner, 0.01))
    view = render(CAMERA, walls + [bottom])[0]
    check = seal_checks(view, [proposal_at(view, 0.0, 0.0)], object_mask(view), ring_margin=0.0)[0]
    assert check.coverage == 1.0 and check.blocking_points == 0  # the cup and the tool would fit...
    assert check.pit_height > 0.05 and check.reason == "pit"  # ...but it is walled in


def test_refined_normal_and_output_fields(box_view):
    tilted = np.array([np.sin(np.radians(8)), 0.0, np.cos(np.radians(8))])  # 8 degrees off the box top
    prop = proposal_at(box_view, 0.0, 0.0, normal=tilted)
    out = seal_quality(box_view, [prop], object_mask(box_view))
    assert len(out) == 1
    assert np.degrees(np.arccos(out[0].normal @ UP)) < 0.5  # approach square to the fitted plane
    assert out[0].pixel == prop.pixel and out[0].view == prop.view
    assert np.array_equal(out[0].position, prop.position) and out[0].primitive == SUCTION_DOWN
    kept_normal = seal_quality(box_view, [prop], object_mask(box_view), refine_normal=False)[0]
    assert np.allclose(kept_normal.normal, tilted)
    # 8 degrees is within the default 12: accepted, but scored below the square spot
    assert kept_normal.score < seal_quality(box_view, [proposal_at(box_view, 0.0, 0.0)])[0].score
    assert seal_checks(box_view, [prop], max_angle=np.radians(5))[0].reason == "angle"


def test_empty_and_hidden_proposals(box_view):
    assert seal_quality(box_view, []) == []
    centre = proposal_at(box_view, 0.0, 0.0)
    hidden = SuctionProposal(centre.position - np.array([0.0, 0.0, 0.02]), UP, SUCTION_DOWN, 0.9, centre.pixel)
    assert seal_checks(box_view, [hidden])[0].reason == "unseen"


@pytest.mark.parametrize("call, match", [
    (lambda v, p: seal_quality("view", [p]), "view: expected a CameraView"),
    (lambda v, p: seal_quality(v, p), "proposals: expected a list"),
    (lambda v, p: seal_quality(v, [p, "spot"]), r"proposals\[1\]: expected a SuctionProposal"),
    (lambda v, p: seal_quality(v, [SuctionProposal(np.array([np.nan, 0, 0]), UP, SUCTION_DOWN, 0.5, (0, 0))]),
     r"proposals\[0\].position"),
    (lambda v, p: seal_quality(v, [SuctionProposal(p.position, np.zeros(3), SUCTION_DOWN, 0.5, (0, 0))]),
     r"proposals\[0\].normal"),
    (lambda v, p: seal_quality(v, [p], np.ones((3, 3), bool)), "mask: expected shape"),
    (lambda v, p: seal_quality(v, [p], context_views=v), "context_views: expected a list"),
    (lambda v, p: seal_quality(v, [p], context_views=[None]), r"context_views\[0\]: expected a CameraView"),
    (lambda v, p: seal_quality(v, [p], cup_radius=-0.01), "cup_radius: expected a positive"),
    (lambda v, p: seal_quality(v, [p], min_coverage=1.5), "min_coverage"),
    (lambda v, p: seal_quality(v, [p], ring_samples=2.5), "ring_samples: expected an integer"),
    (lambda v, p: seal_quality(v, [p], tool_radius=0.005), "tool_radius: expected >= cup_radius"),
    (lambda v, p: seal_quality(v, [p], refine_normal="yes"), "refine_normal: expected True or False"),
    (lambda v, p: seal_quality(v, [p], cup_radious=0.01), r"unknown setting\(s\) \['cup_radious'\]"),
])
def test_bad_inputs_name_the_input(box_view, call, match):
    with pytest.raises(PerceptionInputError, match=match):
        call(box_view, proposal_at(box_view, 0.0, 0.0))
