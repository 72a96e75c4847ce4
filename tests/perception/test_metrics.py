"""perception.metrics on hand-made labels whose precision is known."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
import pytest

from perception.errors import PerceptionInputError
from perception.metrics import (
    SELECTIONS,
    Counts,
    GraspLabel,
    grasp_outcomes,
    grasp_proposal_counts,
    pool,
    precisions,
    suction_map_counts,
    suction_proposal_counts,
    table_json,
    table_markdown,
)

GOOD, BAD, NONE = 128, 0, 255


@dataclass
class P:  # the fields of SuctionProposal / GraspProposal the metrics read
    pixel: tuple
    angle: float = 0.0


def ramp_map():
    """10 x 10 map, pixel i (row-major) has affordance i / 100: pixel 99 is the best."""
    return (np.arange(100, dtype=np.float32) / 100).reshape(10, 10)


def label_of(good=(), bad=()):
    lab = np.full(100, NONE, np.uint8)
    lab[list(good)] = GOOD
    lab[list(bad)] = BAD
    return lab.reshape(10, 10)


def test_dense_suction_precision_at_each_selection():
    lab = label_of(good=(99, 97, 95, 92, 90, 50), bad=(98, 94, 93, 10))
    c = suction_map_counts(ramp_map(), lab)
    assert c["top-1"] == Counts(1, 0)  # pixel 99
    assert c["top 1%"] == Counts(1, 0)  # 1 pixel
    assert c["top 5%"] == Counts(3, 1)  # pixels 95..99; 96 unlabelled
    assert c["top 10%"] == Counts(5, 3)  # pixels 90..99; 91, 96 unlabelled
    p = precisions(c)
    assert list(p) == list(SELECTIONS)
    assert p == {"top-1": 1.0, "top 1%": 1.0, "top 5%": 0.75, "top 10%": 0.625}


def test_dense_ties_are_all_taken_and_zeros_never():
    aff = np.zeros((10, 10), np.float32)
    aff[0, :4] = 0.5  # four tied best pixels, the rest never predicted
    lab = label_of(good=(0, 1), bad=(2, 50, 60))
    c = suction_map_counts(aff, lab)
    assert c["top-1"] == Counts(2, 1)  # all within 1e-4 of the maximum
    assert c["top 1%"] == Counts(2, 1)  # the 1st-largest value is 0.5: its ties come along
    assert c["top 10%"] == Counts(2, 1)  # the 10th largest is 0: zeros are not predictions
    nothing = suction_map_counts(np.zeros((10, 10), np.float32), lab)
    assert all(v == Counts() for v in nothing.values())
    assert precisions(nothing)["top-1"] is None


def test_proposal_suction_precision_uses_the_ranked_list():
    lab = label_of(good=(0, 2), bad=(1, 3))
    # 40 proposals: top-1 = 1, top 1% = 1, top 5% = 2, top 10% = 4.
    pix = [(0, 0), (1, 0), (2, 0), (3, 0)] + [(5, 5)] * 36  # pixel (u, v) = (col, row)
    c = suction_proposal_counts([P(p) for p in pix], lab)
    assert c["top-1"] == Counts(1, 0) and c["top 1%"] == Counts(1, 0)
    assert c["top 5%"] == Counts(1, 1) and c["top 10%"] == Counts(2, 2)
    with pytest.raises(PerceptionInputError, match="outside"):
        suction_proposal_counts([P((10, 0))], lab)


def test_grasp_matching_tolerances():
    labels = [GraspLabel((10, 10), 0.0, True), GraspLabel((30, 30), math.radians(90), False)]
    props = [
        P((12, 12), math.radians(10)),  # 2.8 px, 10 deg: good
        P((15, 10), 0.0),  # 5 px: too far
        P((10, 10), math.radians(170)),  # 10 deg the other way round (mod 180): good
        P((10, 10), math.radians(168.5)),  # 11.5 deg: no match
        P((10, 14), math.radians(-11.25)),  # exactly at both tolerances: good
        P((30, 31), math.radians(95)),  # the bad label
        P((30, 30), math.radians(0)),  # right place, wrong angle: no match
    ]
    assert grasp_outcomes(props, labels).tolist() == [1, 0, 1, 0, 1, -1, 0]
    # Tuples work as labels too.
    assert grasp_outcomes(props[:1], [((10, 10), 0.0, True)]).tolist() == [1]
    assert grasp_outcomes(props, []).tolist() == [0] * len(props)


def test_grasp_nearest_label_decides_and_ties_count_as_bad():
    labels = [GraspLabel((50, 50), 0.0, True), GraspLabel((53, 50), 0.0, False)]
    props = [P((51, 50)), P((52, 50)), P((51.5, 50))]
    assert grasp_outcomes(props, labels).tolist() == [1, -1, -1]


def test_grasp_counts_and_pooling():
    labels = [GraspLabel((10, 10), 0.0, True), GraspLabel((40, 40), 0.0, False)]
    ranked = [P((10, 10)), P((40, 40)), P((11, 10)), P((90, 90))] + [P((40, 41))] * 16  # 20 proposals
    c = grasp_proposal_counts(ranked, labels)
    assert c["top-1"] == Counts(1, 0) and c["top 5%"] == Counts(1, 0)
    assert c["top 10%"] == Counts(1, 1)  # first 2
    other = {"top-1": Counts(0, 1), "top 1%": Counts(0, 1), "top 5%": Counts(0, 1), "top 10%": Counts(2, 0)}
    total = pool([c, other])
    assert total["top-1"] == Counts(1, 1) and total["top 10%"] == Counts(3, 1)
    assert precisions(total) == {"top-1": 0.5, "top 1%": 0.5, "top 5%": 0.5, "top 10%": 0.75}


def test_table_markdown_and_json_layout():
    results = {
        "baseline": {
            "suction": {"top-1": 0.5, "top 1%": Counts(3, 1), "top 5%": 0.25, "top 10%": None},
            "grasp": {"top-1": 1.0, "top 1%": 0.0, "top 5%": 0.125, "top 10%": 0.1},
        },
        "suction only": {"suction": {"top-1": 0.9}},
    }
    md = table_markdown(results)
    assert md == (
        "| Method | Suction top-1 | Suction top 1% | Suction top 5% | Suction top 10% | Grasping top-1 "
        "| Grasping top 1% | Grasping top 5% | Grasping top 10% |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|\n"
        "| baseline | 50.0 | 75.0 | 25.0 | - | 100.0 | 0.0 | 12.5 | 10.0 |\n"
        "| suction only | 90.0 | - | - | - | - | - | - | - |\n"
    )
    back = json.loads(table_json(results))
    assert back["baseline"]["suction"] == {"top-1": 0.5, "top 1%": 0.75, "top 5%": 0.25, "top 10%": None}
    assert back["suction only"] == {"suction": {"top-1": 0.9, "top 1%": None, "top 5%": None, "top 10%": None}}


def test_metrics_reject_bad_input():
    with pytest.raises(PerceptionInputError, match="label"):
        suction_map_counts(ramp_map(), np.full((10, 10), 7, np.uint8))  # not 0 / 128 / 255
    with pytest.raises(PerceptionInputError, match="shape"):
        suction_map_counts(ramp_map(), np.full((10, 11), NONE, np.uint8))
    with pytest.raises(PerceptionInputError, match="integer"):
        suction_map_counts(ramp_map(), np.full((10, 10), 128.0))
    bad = ramp_map()
    bad[0, 0] = np.nan
    with pytest.raises(PerceptionInputError, match="affordance"):
        suction_map_counts(bad, label_of())
    with pytest.raises(PerceptionInputError, match="pixel_tolerance"):
        grasp_outcomes([P((0, 0))], [], pixel_tolerance=-1)
    with pytest.raises(PerceptionInputError, match="results"):
        table_markdown({"m": {"suction": {"top-1": 1.5}}})
    with pytest.raises(PerceptionInputError, match="results"):
        table_markdown({"m": {"suction-ish": {}}})
