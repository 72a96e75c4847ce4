"""The colour fusion of a learned recognizer: its temperature chosen on validation data
(hand-computed cases), missing colour distances, and answers that the colour can decide."""
import math

import numpy as np
import pytest

from perception.recognition_fusion import TEMPERATURES, calibrate, fuse, log_likelihood


def test_log_likelihood_of_the_true_column_by_hand():
    logits = np.array([[0.0, math.log(3.0)], [0.0, 0.0]])
    # Row 0: p(item 1) = 3 / 4; row 1: p(item 0) = 1 / 2.
    assert log_likelihood(logits, np.array([1, 0])) == pytest.approx((math.log(0.75) + math.log(0.5)) / 2)


def test_colour_right_three_times_in_four_gets_the_temperature_computed_by_hand():
    # Two items, the colour distance gap is 1; the colour is right on 3 of 4 samples. The
    # log-likelihood 3/4 log s(1/T) + 1/4 log s(-1/T) peaks where s(1/T) = 3/4: T = 1 / ln 3
    # = 0.910; of the candidates 10^(-0.05) = 0.891 (1/T = 1.122) is the nearest in 1/T
    # to ln 3 = 1.099 (1/T = 1.0 is 0.099 away), and the log-likelihood is concave in 1/T.
    colour = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0], [1.0, 0.0]])
    truth = np.zeros(4, int)
    t = calibrate(colour, truth, prior=np.zeros((4, 2)), allow_none=True)
    assert t == pytest.approx(10 ** -0.05)


def test_a_colour_that_is_always_right_is_trusted_most_and_a_misleading_one_not_at_all():
    colour = np.array([[0.1, 0.4, 0.5], [0.6, 0.2, 0.9]])
    truth = np.array([0, 1])
    prior = np.zeros((2, 3))
    assert calibrate(colour, truth, prior=prior, allow_none=True) == TEMPERATURES[0]
    assert calibrate(colour, np.array([2, 2]), prior=prior, allow_none=True) is None
    # Without the choice of none, the weakest colour candidate is what remains.
    assert calibrate(colour, np.array([2, 2]), prior=prior) == TEMPERATURES[-1]


def test_the_networks_calibration_is_kept_when_the_colour_adds_nothing():
    net = np.array([[0.0, 2.0], [0.0, 2.0]])  # calibrated: already sure and right
    colour = np.array([[0.5, 0.5], [0.5, 0.5]])  # says nothing
    assert calibrate(colour, np.array([0, 0]), prior=net, allow_none=True) is None


def test_fuse_adds_the_colour_log_likelihood_and_counts_a_missing_item_as_the_worst():
    net = np.array([1.0, 1.0, 1.0])
    colour = np.array([0.2, np.inf, 0.6])
    assert fuse(net, colour, 0.5) == pytest.approx([1.4, 2.2, 2.2])
    assert fuse(net, colour, None) is net
    assert fuse(net, np.full(3, np.inf), 0.5) == pytest.approx([3.0, 3.0, 3.0])  # no colour: no preference
