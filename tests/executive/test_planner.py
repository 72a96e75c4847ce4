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
    assert d.explanation[0] == {"primitive": "suction-down", "score": 0.95, "position": [0.01, 0.0, 0.0]}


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
    assert all(abs(x) < 0.3 and abs(y) < 0.2 for x, y, _ in spots)
    with pytest.raises(ValueError):
        pl.choose_bin([])
