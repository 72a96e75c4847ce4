"""perception.surface_colour: the same surface in light and shade matches, other colours do not."""
import numpy as np
import pytest

from perception.errors import PerceptionInputError
from perception.surface_colour import patch_colour, same_colour


def swatch(rgb, size=9):
    return np.full((size, size, 3), rgb, np.uint8)


def colour(rgb):
    return patch_colour(swatch(rgb), (4, 4))


def test_a_face_in_shade_matches_its_lit_side_and_other_hues_do_not():
    orange, shaded = colour((242, 140, 13)), colour((150, 87, 8))
    assert same_colour(orange, shaded)
    assert not same_colour(orange, colour((230, 210, 25)))  # yellow
    assert not same_colour(orange, colour((217, 31, 26)))  # red


def test_greys_are_told_apart_by_lightness():
    white, light, black = colour((235, 235, 230)), colour((220, 220, 215)), colour((30, 30, 30))
    assert same_colour(white, light) and not same_colour(white, black)
    assert not same_colour(white, colour((50, 200, 240)))  # cyan is not white


def test_the_patch_median_ignores_a_stray_pixel_and_bad_input_is_named():
    img = swatch((242, 140, 13))
    img[4, 4] = (0, 0, 255)
    assert same_colour(patch_colour(img, (4, 4)), colour((242, 140, 13)))
    with pytest.raises(PerceptionInputError, match="outside"):
        patch_colour(img, (20, 4))
    with pytest.raises(PerceptionInputError, match="uint8"):
        patch_colour(img.astype(float), (4, 4))
