"""The planner: ranking, suppression near failures, spaced alternatives, bin choice."""
from dataclasses import dataclass

import numpy as np
import pytest

from executive.clock import ManualClock
from executive.config import PlannerConfig
from executive.planner import Planner


@dataclass(frozen=True)
class Prop:
    position: tuple
    score: float
    primitive: str = "suction-down"


def planner(**kw):
    return Planner(PlannerConfig(**kw), ManualClock())


def test_best_first_and_alternatives_at_least_spacing_apart():
    pl = planner(alternatives=3, alternative_spacing=0.03)
    props = [Prop((0.0, 0, 0), 0.9), Prop((0.01, 0, 0), 0.95), Prop((0.05, 0, 0), 0.5), Prop((0.10, 0, 0), 0.7),
             Prop((0.2, 0, 0), 0.1)]
    d = pl.decide(props)
    assert [p.score for p in d.alternatives] == [0.95, 0.7, 0.5]
    pos = [np.array(p.position) for p in d.alternatives]
    assert all(np.linalg.norm(a - b) >= 0.03 for i, a in enumerate(pos) for b in pos[i + 1:])
    assert d.considered == 5 and d.suppressed == 0
    assert d.explanation[0] == {"primitive": "suction-down", "score": 0.95, "gamma": 1.0, "weighted": 0.95,
                                "position": [0.01, 0.0, 0.0]}


def test_failed_spot_is_suppressed_for_that_primitive_only():
    clock = ManualClock()
    pl = Planner(PlannerConfig(suppression_radius=0.02), clock)
    failed = Prop((0.0, 0.0, 0.0), 0.9)
    pl.record(failed, False, "no seal")
    near = Prop((0.015, 0.0, 0.0), 0.99)
    far = Prop((0.06, 0.0, 0.0), 0.5)
    side = Prop((0.01, 0.0, 0.0), 0.8, "suction-side")  # same spot, other primitive
    d = pl.decide([near, far, side])
    assert d.suppressed == 1
    assert near not in d.alternatives and far in d.alternatives and side in d.alternatives
    assert pl.history[0].time == 0.0 and not pl.history[0].success


def test_a_leak_suppresses_suction_over_about_an_object_but_not_grasps():
    pl = Planner(PlannerConfig(suppression_radius=0.02, leak_suppression_radius=0.06), ManualClock())
    pl.record(Prop((0.0, 0.0, 0.0), 0.9), False, "leak")  # contact, partial vacuum: a porous surface
    same_object = Prop((0.045, 0.0, 0.0), 0.95)
    side = Prop((0.0, 0.04, 0.0), 0.9, "suction-side")
    grasp = Prop((0.03, 0.0, 0.0), 0.9, "grasp-down")
    elsewhere = Prop((0.2, 0.0, 0.0), 0.5)
    d = pl.decide([same_object, side, grasp, elsewhere])
    assert d.suppressed == 2 and set(map(id, d.alternatives)) == {id(grasp), id(elsewhere)}
    pl2 = Planner(PlannerConfig(suppression_radius=0.02, leak_suppression_radius=0.06), ManualClock())
    pl2.record(Prop((0.0, 0.0, 0.0), 0.9), False, "no seal")  # an edge or a slope: only the 2 cm rule
    assert pl2.decide([same_object]).alternatives == [same_object]


def test_suction_spots_the_colour_of_a_leaked_surface_are_doubted_for_the_rest_of_the_task():
    from perception.surface_colour import patch_colour
    planner = Planner(PlannerConfig(leaky_look_factor=0.25), ManualClock())
    orange = patch_colour(np.full((5, 5, 3), (242, 140, 13), np.uint8), (2, 2))
    shade = patch_colour(np.full((5, 5, 3), (150, 87, 8), np.uint8), (2, 2))
    blue = patch_colour(np.full((5, 5, 3), (26, 64, 217), np.uint8), (2, 2))
    assert planner.leak_factor(orange) == 1.0
    planner.note_leak(orange)
    assert planner.leak_factor(shade) == 0.25 and planner.leak_factor(blue) == 1.0


def test_a_success_suppresses_nothing():
    pl = planner()
    pl.record(Prop((0.0, 0.0, 0.0), 0.9), True)
    assert pl.decide([Prop((0.001, 0.0, 0.0), 0.9)]).alternatives


def test_zero_scores_are_never_tried():
    assert planner().decide([Prop((0, 0, 0), 0.0)]).empty


def test_bins_fill_evenly_and_spots_cycle():
    pl = planner()
    chosen = []
    for _ in range(4):
        name = pl.choose_bin(["a", "b"])
        pl.placed(name)
        chosen.append(name)
    assert chosen == ["a", "b", "a", "b"]
    spots = {tuple(np.round(pl.place_spot((0, 0, 0), (0.6, 0.4), i), 3)) for i in range(6)}
    assert len(spots) == 6
    assert all(abs(x) <= 0.15 and abs(y) <= 0.1 for x, y, _ in spots)  # the middle half: clear of the walls
    with pytest.raises(ValueError):
        pl.choose_bin([])


def test_drop_points_are_each_used_once_then_the_lowest_pile_gets_the_next():
    pl = planner()
    tops = [0.05, 0.20, 0.06, 0.10, 0.03, 0.08]  # where the tool touched at each drop point
    first = []
    for z in tops:
        index = pl.place_index("a")
        first.append(index)
        pl.note_pile_top("a", index, z)
    assert first == [0, 1, 2, 3, 4, 5]  # in turn while some drop point is still unused
    assert pl.place_index("a") == 4  # the lowest pile
    pl.note_pile_top("a", 4, 0.25)  # ...now the highest
    assert pl.place_index("a") == 0
    assert pl.place_index("b") == 0  # each bin keeps its own piles
    assert pl.choose_bin(["a", "b"]) == "b"  # and the count that fills bins evenly


def test_suction_first_then_grasps_at_full_weight():
    clock = ManualClock()
    pl = Planner(PlannerConfig(), clock)
    suction, grasp = Prop((0.0, 0, 0), 0.6), Prop((0.1, 0, 0), 0.9, "grasp-down")
    assert pl.gamma("grasp-down") == 0.5 and pl.gamma("flush-grasp") == 0.5 and pl.gamma("suction-down") == 1.0
    assert pl.decide([grasp, suction]).alternatives[0] is suction  # 0.9 * 0.5 < 0.6
    clock.advance(180.0)
    assert pl.gamma("grasp-down") == 1.0
    d = pl.decide([grasp, suction])
    assert d.alternatives[0] is grasp and d.gammas == {"grasp-down": 1.0, "suction-down": 1.0}


def test_a_failing_primitive_loses_weight_within_the_window():
    clock = ManualClock()
    pl = Planner(PlannerConfig(), clock)
    spots = [Prop((0.1 * i, 0, 0), 0.5) for i in range(5)]
    gammas = []
    for spot in spots:
        gammas.append(pl.gamma("suction-down"))
        pl.record(spot, False, "no seal")
        clock.advance(10.0)
    gammas.append(pl.gamma("suction-down"))
    assert gammas == [1.0, 1.0, 0.5, 0.5, 0.25, 0.25]  # 0, 1 failures; 2, 3; more than 3
    assert pl.gamma("suction-side") == 1.0
    clock.advance(180.0)  # the failures age out of the 3-minute window
    assert pl.recent_failures("suction-down") == 0 and pl.gamma("suction-down") == 1.0


def test_a_blocked_approach_counts_against_its_primitive_a_refusal_does_not():
    clock = ManualClock()
    pl = Planner(PlannerConfig(suction_first_s=0.0), clock)
    grasps = [Prop((0.1 * i, 0, 0), 0.8, "grasp-down") for i in range(4)]
    for g in grasps[:2]:
        pl.reject(g, "unsafe: path leaves every workspace box")  # never moved: no failure of the primitive
    assert pl.recent_failures("grasp-down") == 0 and pl.gamma("grasp-down") == 1.0
    for g in grasps[2:]:
        clock.advance(5.0)
        pl.reject(g, "approach blocked", blocked=True)  # set out and was stopped on the way down
    assert pl.recent_failures("grasp-down") == 2 and pl.gamma("grasp-down") == 0.5
    # both kinds are suppressed at their spots; the blocked ones also let suction win elsewhere
    assert all(pl.suppressed(g) for g in grasps)
    d = pl.decide([Prop((0.5, 0, 0), 0.8, "grasp-down"), Prop((0.7, 0, 0), 0.5)])
    assert d.alternatives[0].primitive == "suction-down"


def test_gammas_multiply_and_come_from_the_config():
    clock = ManualClock()
    pl = Planner(PlannerConfig(grasp_gamma_early=0.8, gamma_after_2_failures=0.6), clock)
    for i in range(2):
        pl.record(Prop((0.1 * i, 0, 0), 0.5, "grasp-down"), False)
    assert pl.gamma("grasp-down") == pytest.approx(0.8 * 0.6)
    pl.record(Prop((0.5, 0, 0), 0.5, "grasp-down"), True)  # successes don't count as failures
    assert pl.recent_failures("grasp-down") == 2
