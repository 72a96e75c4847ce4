"""The pick task's target prior: wanted items' colours back-projected onto a bin image."""
import numpy as np
import pytest

from perception.errors import PerceptionInputError
from perception.target_prior import target_histogram, target_likelihood


def product_shot(rgb, size=64):
    """A studio shot: the product as a disc on a white backdrop."""
    img = np.full((size, size, 3), 255, np.uint8)
    yy, xx = np.mgrid[:size, :size]
    img[(yy - size / 2) ** 2 + (xx - size / 2) ** 2 < (size / 3) ** 2] = rgb
    return img


def bin_image():
    img = np.full((120, 160, 3), (90, 90, 95), np.uint8)  # grey bin floor
    img[20:50, 20:60] = (200, 30, 30)  # a red object
    img[70:100, 100:140] = (30, 60, 200)  # a blue object
    return img


def test_the_wanted_items_pixels_score_high_and_others_low():
    like = target_likelihood(bin_image(), target_histogram([product_shot((210, 40, 35))]))
    assert like.shape == (120, 160) and like.dtype == np.float32
    assert like[35, 40] > 0.8  # on the red target
    assert like[85, 120] < 0.1  # on the blue non-target
    assert like[5, 150] < 0.05  # grey floor: no hue evidence


def test_a_spot_just_beside_a_target_still_counts():
    like = target_likelihood(bin_image(), target_histogram([product_shot((210, 40, 35))]))
    assert like[35, 63] > 0.3  # 3 px off the red object's edge


def test_bad_inputs_are_named():
    with pytest.raises(PerceptionInputError, match="product_images"):
        target_histogram([])
    with pytest.raises(PerceptionInputError, match="color"):
        target_likelihood(np.zeros((4, 4), np.uint8), target_histogram([product_shot((0, 200, 0))]))
    with pytest.raises(PerceptionInputError, match="hist"):
        target_likelihood(bin_image(), np.zeros((3, 3), np.float32))
