"""perception.recognition: cross-domain descriptor matching and the weight-aided decision."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from perception.errors import PerceptionInputError
from perception.recognition import (
    FEATURE_LEN,
    HIST_LEN,
    HUE_BINS,
    SAT_BINS,
    ProductIndex,
    descriptor_distance,
    features,
    identify,
    product_mask,
)

SIZE = 240

# name: (shape, size in px, RGB)
ITEMS = {
    "red_box": ("rect", (120, 60), (200, 30, 30)),
    "red_cup": ("disc", (90, 90), (200, 30, 30)),
    "blue_ball": ("disc", (100, 100), (40, 70, 200)),
    "green_bottle": ("rect", (160, 40), (40, 160, 60)),
    "yellow_duck": ("ellipse", (110, 70), (230, 200, 40)),
    "black_remote": ("rect", (150, 50), (25, 25, 30)),
}


def draw(shape, size, rgb, angle=0.0, scale=1.0, background=(255, 255, 255)):
    """(image, mask) of one flat-coloured object centred on a uniform background."""
    img = np.empty((SIZE, SIZE, 3), np.uint8)
    img[:] = background
    mask = np.zeros((SIZE, SIZE), np.uint8)
    w, h = size[0] * scale, size[1] * scale
    centre = (SIZE / 2, SIZE / 2)
    if shape == "rect":
        pts = cv2.boxPoints((centre, (w, h), angle)).astype(np.int32)
        cv2.fillPoly(mask, [pts], 1)
    else:  # disc / ellipse
        cv2.ellipse(mask, (int(centre[0]), int(centre[1])), (int(w / 2), int(h / 2)), angle, 0, 360, 1, -1)
    img[mask.astype(bool)] = rgb
    # A darker stripe (a label) so the objects are not perfectly uniform.
    stripe = mask.astype(bool) & (np.abs(np.arange(SIZE)[None, :] - SIZE / 2) < 6)
    img[stripe] = (np.array(rgb) * 0.7).astype(np.uint8)
    return img, mask.astype(bool)


def product_images(name):
    shape, size, rgb = ITEMS[name]
    return [draw(shape, size, rgb, angle=a)[0] for a in (0.0, 90.0)]


def observed(name, seed=0, gain=0.6, cast=(1.0, 0.95, 0.8)):
    """The held object as the recognition camera sees it: rotated, smaller, dimmer,
    colour-cast, noisy, on a dark cluttered background."""
    shape, size, rgb = ITEMS[name]
    img, mask = draw(shape, size, rgb, angle=30.0, scale=0.8, background=(50, 50, 50))
    rng = np.random.default_rng(seed)
    f = img.astype(np.float32)
    f[mask] *= gain * np.array(cast, np.float32)
    f += rng.normal(0, 4, f.shape)
    return np.clip(f, 0, 255).astype(np.uint8), mask


@pytest.fixture(scope="module")
def index():
    return ProductIndex([(name, product_images(name)) for name in ITEMS])


def test_each_item_matches_itself_across_the_domain_gap(index):
    assert index.names == list(ITEMS)
    for name in ITEMS:
        img, mask = observed(name)
        d = index.distances(img, mask)
        assert set(d) == set(ITEMS) and all(0 <= v <= 1 for v in d.values())
        assert min(d, key=d.get) == name, (name, d)


def test_descriptor_is_robust_to_illumination_but_not_to_colour():
    img, mask = draw("rect", (120, 60), (200, 30, 30))
    dim = (img.astype(np.float32) * 0.5).astype(np.uint8)
    f, f_dim = features(img, mask), features(dim, mask)
    assert f.shape == (FEATURE_LEN,) and f.dtype == np.float32
    assert abs(f[:HIST_LEN].sum() - 1.0) < 1e-5
    assert descriptor_distance(f, f_dim) < 0.05
    blue, _ = draw("rect", (120, 60), (40, 70, 200))
    assert descriptor_distance(f, features(blue, mask)) > 0.5


def test_grey_pixels_do_not_vote_for_a_hue():
    img, mask = draw("rect", (120, 60), (128, 128, 128))
    f = features(img, mask)
    assert f[: HUE_BINS * SAT_BINS].sum() < 1e-6
    assert abs(f[HUE_BINS * SAT_BINS : HIST_LEN].sum() - 1.0) < 1e-6
    # ...so a grey object is far from a coloured one of the same shape (0.8 is the
    # most two same-shape descriptors can differ).
    red, _ = draw("rect", (120, 60), (200, 30, 30))
    assert descriptor_distance(f, features(red, mask)) > 0.5


def test_shape_cues_are_aspect_and_extent():
    _, rect = draw("rect", (120, 60), (200, 30, 30), angle=25.0)
    _, disc = draw("disc", (100, 100), (200, 30, 30))
    aspect_r, extent_r = features(np.zeros((SIZE, SIZE, 3), np.uint8), rect)[HIST_LEN:]
    aspect_d, extent_d = features(np.zeros((SIZE, SIZE, 3), np.uint8), disc)[HIST_LEN:]
    assert aspect_r == pytest.approx(0.5, abs=0.03) and extent_r == pytest.approx(1.0, abs=0.05)
    assert aspect_d == pytest.approx(1.0, abs=0.03) and extent_d == pytest.approx(math.pi / 4, abs=0.03)


def test_product_mask_finds_the_object_on_a_plain_backdrop():
    img, truth = draw("ellipse", (110, 70), (230, 200, 40))
    m = product_mask(img)
    iou = (m & truth).sum() / (m | truth).sum()
    assert iou > 0.95
    grey_bg, truth2 = draw("rect", (120, 60), (200, 30, 30), background=(180, 180, 180))
    m2 = product_mask(grey_bg, background_rgb=(180, 180, 180))
    assert (m2 & truth2).sum() / (m2 | truth2).sum() > 0.95
    assert not product_mask(np.full((50, 50, 3), 255, np.uint8)).any()


def test_empty_or_bad_input_raises():
    img, mask = draw("rect", (120, 60), (200, 30, 30))
    with pytest.raises(PerceptionInputError, match="empty"):
        features(img, np.zeros_like(mask))
    with pytest.raises(PerceptionInputError, match="mask"):
        features(img, mask[:10])
    with pytest.raises(PerceptionInputError, match="uint8"):
        features(img.astype(np.float32), mask)
    with pytest.raises(PerceptionInputError, match="no product"):
        ProductIndex([("ghost", [np.full((50, 50, 3), 255, np.uint8)])])
    with pytest.raises(PerceptionInputError, match="duplicate"):
        ProductIndex([("a", [img]), ("a", [img])])
    with pytest.raises(PerceptionInputError, match="items"):
        ProductIndex([])


MASSES = {"red_box": 0.200, "red_cup": 0.120, "blue_ball": 0.350}


def test_identify_from_weight_alone_when_visuals_are_ambiguous():
    tie = {name: 0.2 for name in MASSES}
    r = identify(tie, 0.123, MASSES)
    assert r.name == "red_cup" and r.confidence > 0.99 and not r.double_pick
    assert [c[0] for c in r.candidates][0] == "red_cup"
    assert abs(sum(p for _, p in r.candidates) - 1.0) < 1e-9
    assert r.measured_mass == pytest.approx(0.123) and r.visual_distance == tie


def test_weight_likelihood_is_gaussian_in_the_scale_delta():
    # Both items are within the plausibility gate; the posterior follows the Gaussian.
    r = identify({"a": 0.3, "b": 0.3}, 0.202, {"a": 0.200, "b": 0.210}, mass_sigma=0.01)
    expected = 1.0 / (1.0 + math.exp(-0.5 * (0.8**2 - 0.2**2)))
    assert r.name == "a" and r.confidence == pytest.approx(expected, rel=1e-6)
    # ...and the visual likelihood exp(-d / T) multiplies in.
    r2 = identify({"a": 0.3, "b": 0.25}, 0.202, {"a": 0.200, "b": 0.210}, mass_sigma=0.01, visual_temperature=0.05)
    la, lb = -0.3 / 0.05 - 0.5 * 0.2**2, -0.25 / 0.05 - 0.5 * 0.8**2
    assert r2.name == "b" and r2.confidence == pytest.approx(1 / (1 + math.exp(la - lb)), rel=1e-6)


def test_identify_from_visuals_alone():
    d = {"red_box": 0.05, "red_cup": 0.20, "blue_ball": 0.60}
    r = identify(d, None, MASSES)
    assert r.name == "red_box" and not r.double_pick
    probs = dict(r.candidates)
    assert probs["red_box"] > probs["red_cup"] > probs["blue_ball"]
    assert r.confidence == pytest.approx(probs["red_box"])
    assert [n for n, _ in r.candidates] == ["red_box", "red_cup", "blue_ball"]
    assert identify(d, None, None).name == "red_box"  # masses optional


def test_weight_overrules_a_close_visual_call():
    d = {"red_box": 0.10, "red_cup": 0.12, "blue_ball": 0.60}  # box and cup look alike
    r = identify(d, 0.118, MASSES)
    assert r.name == "red_cup"
    assert dict(r.candidates)["red_box"] == 0.0  # 8 sigma off: ruled out


def test_double_pick_is_flagged_when_nothing_weighs_that_much():
    d = {"red_box": 0.05, "red_cup": 0.30, "blue_ball": 0.60}
    r = identify(d, 0.41, MASSES)  # two red boxes; no single item weighs 410 g
    assert r.double_pick and r.name == "red_box"
    # Too light for everything: nothing plausible, no double pick.
    r2 = identify(d, 0.02, MASSES)
    assert r2.name is None and not r2.double_pick and r2.confidence == 0.0
    # Heavier than every item but not 1.5 x the visually chosen one: not explained either.
    r3 = identify({"blue_ball": 0.05, "red_box": 0.5}, 0.45, MASSES)
    assert r3.name is None and not r3.double_pick


def test_visual_gate_and_unknown_masses():
    d = {"red_box": 0.70, "red_cup": 0.80}
    assert identify(d, None, MASSES, max_visual_distance=0.5).name is None
    # An item without a catalogue mass cannot be ruled out by the scale.
    r = identify({"red_box": 0.1, "mystery": 0.1}, 0.9, {"red_box": 0.2})
    assert r.name == "mystery"


def test_identify_rejects_bad_input():
    with pytest.raises(PerceptionInputError, match="visual_distance"):
        identify({"a": float("nan")}, None, {})
    with pytest.raises(PerceptionInputError, match="masses"):
        identify({"a": 0.1}, 0.1, {"a": -1.0})
    with pytest.raises(PerceptionInputError, match="measured_mass"):
        identify({"a": 0.1}, float("inf"), {"a": 1.0})
    with pytest.raises(PerceptionInputError, match="mass_sigma"):
        identify({"a": 0.1}, 0.1, {"a": 1.0}, mass_sigma=0.0)
    assert identify({}, None, {}).name is None
