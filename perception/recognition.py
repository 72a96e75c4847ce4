"""Recognition of a held object: cross-domain colour matching plus the scale's weight.

The ARC 2017 system grasps first and recognises after: the held object is imaged by
cameras looking up at it and matched against *product images* taken in another domain
(plain uniform background, canonical poses, studio lighting). The paper learns a
two-stream embedding for that; this module is the training-free baseline the rest of
pickfirst can run on: a descriptor that survives the domain gap reasonably well, and a
Bayesian combination with the weight measured by the bin's scale, which in practice
resolves most visual ambiguity.

Descriptor (`features`), all from pixels inside the object mask:

* an L1-normalised hue x saturation histogram (16 x 4 bins, both soft-binned, hue on
  its circle) where each pixel votes with weight = its chroma confidence
  c = saturation x min(1, value / 0.2): hue and saturation do not change when the light
  gets brighter or dimmer, and grey or dark pixels, whose hue is noise, do not vote
  for a hue;
* the remaining weight 1 - c of each pixel goes to 4 brightness bins of value / (the
  object's 90th-percentile value): relative, so a dimmer light does not move it, and
  light and dark parts of grey objects (labels, print) are still told apart;
* two shape cues from the mask: aspect ratio (short / long side) of its minimum-area
  rectangle and its extent (mask area / rectangle area, holes filled), each in [0, 1].

Distance (`descriptor_distance`): (chi2 + 0.25 x mean |shape difference|) / 1.25 in
[0, 1], chi2 = 0.5 sum (p - q)^2 / (p + q) over the histogram part.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from perception.errors import PerceptionInputError
from perception.geometry import validate_color, validate_mask
from perception.held import crop, held_object_mask
from perception.types import CameraView, RecognitionResult

log = logging.getLogger(__name__)
HUE_BINS = 16
SAT_BINS = 4
VALUE_BINS = 4
HIST_LEN = HUE_BINS * SAT_BINS + VALUE_BINS
SHAPE_LEN = 2
FEATURE_LEN = HIST_LEN + SHAPE_LEN
#: Pixels darker than this (value in [0, 1]) count progressively as achromatic.
DARK_VALUE = 0.2
#: Weight of the shape cues relative to the colour histogram in the distance.
SHAPE_WEIGHT = 0.25

#: Defaults of `identify`.
MASS_SIGMA = 0.01  # kg: scale noise plus catalogue error
VISUAL_TEMPERATURE = 0.05  # a distance gap of 0.05 is a factor e in likelihood
DOUBLE_PICK_RATIO = 1.5
MASS_GATE_SIGMAS = 4.0  # an item further than this from the measured weight cannot be it
#: A recognition view whose held-object mask is smaller than this is not used.
MIN_OBJECT_PIXELS = 30


# -------------------------------------------------------------------- descriptor


def _shape_cues(mask: np.ndarray) -> tuple[float, float]:
    """(aspect, extent) of a non-empty mask, both in (0, 1]."""
    pts = cv2.findNonZero(mask.view(np.uint8))
    (_, _), (w, h), _ = cv2.minAreaRect(pts)
    # minAreaRect measures between pixel centres; a pixel is 1 wide.
    w, h = w + 1.0, h + 1.0
    aspect = min(w, h) / max(w, h)
    # Fill holes (a white label on a white-background product shot) before the extent.
    m = mask.view(np.uint8) * np.uint8(255)
    padded = cv2.copyMakeBorder(m, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    flood = padded.copy()
    cv2.floodFill(flood, None, (0, 0), 255)
    filled_area = int(np.count_nonzero(padded | cv2.bitwise_not(flood)))
    extent = min(1.0, filled_area / (w * h))
    return float(aspect), float(extent)


def features(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Illumination-robust descriptor (FEATURE_LEN,) float32 of the masked object.

    Layout: [hue x saturation histogram (HUE_BINS * SAT_BINS, hue-major),
    value histogram of achromatic weight (VALUE_BINS)] summing to 1, then
    [aspect, extent]. Raises PerceptionInputError on an empty mask.
    """
    image = validate_color(image, name="image")
    mask = validate_mask(mask, image.shape[:2], "mask")
    if not mask.any():
        raise PerceptionInputError("mask: expected at least one object pixel, got an empty mask")
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV_FULL)[mask].astype(np.float32)  # H in 0..255 = full turn
    hue = hsv[:, 0] * np.float32(HUE_BINS / 256.0)
    sat = hsv[:, 1] * np.float32(1.0 / 255.0)
    val = hsv[:, 2] * np.float32(1.0 / 255.0)
    chroma = sat * np.minimum(np.float32(1.0), val * np.float32(1.0 / DARK_VALUE))

    # Hue soft-binned between its two nearest bin centres (circularly), saturation
    # likewise (clamped at the ends): a colour on a bin edge does not flip bins with noise.
    pos = hue - np.float32(0.5)
    lo = np.floor(pos)
    h_frac = pos - lo
    h0 = lo.astype(np.int64) % HUE_BINS
    h1 = (h0 + 1) % HUE_BINS
    spos = np.clip(sat * np.float32(SAT_BINS) - np.float32(0.5), 0.0, SAT_BINS - 1.0)
    s0 = np.minimum(spos.astype(np.int64), SAT_BINS - 2) if SAT_BINS > 1 else np.zeros(spos.shape, np.int64)
    s_frac = spos - s0
    s1 = np.minimum(s0 + 1, SAT_BINS - 1)
    n_hs = HUE_BINS * SAT_BINS
    hist = np.zeros(n_hs)
    for hb, hw in ((h0, 1.0 - h_frac), (h1, h_frac)):
        for sb, sw in ((s0, 1.0 - s_frac), (s1, s_frac)):
            hist += np.bincount(hb * SAT_BINS + sb, weights=chroma * hw * sw, minlength=n_hs)
    # Brightness relative to the object's own bright end: a gain change of the light
    # (studio product shot vs. bin camera) must not move the achromatic votes.
    ref = max(float(np.percentile(val, 90)), 0.05)
    vb = np.minimum((val * np.float32(VALUE_BINS / ref)).astype(np.int64), VALUE_BINS - 1)
    vhist = np.bincount(vb, weights=1.0 - chroma, minlength=VALUE_BINS)
    h = np.concatenate([hist, vhist])
    h /= h.sum()  # every pixel votes exactly 1 in total, so the sum is the pixel count
    aspect, extent = _shape_cues(mask)
    return np.concatenate([h, [aspect, extent]]).astype(np.float32)


def _check_descriptor(f: np.ndarray, name: str) -> np.ndarray:
    f = np.asarray(f, dtype=np.float64)
    if f.shape[-1:] != (FEATURE_LEN,) or not np.isfinite(f).all():
        raise PerceptionInputError(f"{name}: expected finite descriptors of length {FEATURE_LEN}, got shape {f.shape}")
    return f


def descriptor_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray | float:
    """Distance in [0, 1] between descriptors (broadcasts over leading axes of b)."""
    a = _check_descriptor(a, "a")
    b = _check_descriptor(b, "b")
    p, q = a[..., :HIST_LEN], b[..., :HIST_LEN]
    s = p + q
    with np.errstate(invalid="ignore", divide="ignore"):
        chi2 = 0.5 * np.where(s > 0, (p - q) ** 2 / s, 0.0).sum(axis=-1)
    shape = np.abs(a[..., HIST_LEN:] - b[..., HIST_LEN:]).mean(axis=-1)
    d = (chi2 + SHAPE_WEIGHT * shape) / (1.0 + SHAPE_WEIGHT)
    return float(d) if np.ndim(d) == 0 else d


# ------------------------------------------------------------------ product side


def product_mask(image: np.ndarray, background_rgb: Sequence[int] | None = None, tolerance: int = 40) -> np.ndarray:
    """(H, W) bool: pixels of a product image that differ from its uniform background.

    Background colour: `background_rgb`, else the per-channel median of the image's
    one-pixel border (product shots are centred on a plain backdrop). Foreground =
    max over channels of |pixel - background| > `tolerance` (0..255), then a 3x3
    opening to drop sensor noise and JPEG ringing. May be empty.
    """
    image = validate_color(image, name="image")
    if background_rgb is None:
        border = np.concatenate([image[0], image[-1], image[:, 0], image[:, -1]])
        bg = np.median(border, axis=0)
    else:
        bg = np.asarray(background_rgb, dtype=np.float64).reshape(-1)
        if bg.shape != (3,) or not np.isfinite(bg).all() or (bg < 0).any() or (bg > 255).any():
            raise PerceptionInputError(f"background_rgb: expected three values in 0..255, got {background_rgb}")
    if not 0 <= tolerance < 255:
        raise PerceptionInputError(f"tolerance: expected 0..254, got {tolerance}")
    ref = np.empty_like(image)
    ref[...] = np.round(bg).astype(np.uint8)
    diff = cv2.absdiff(image, ref)
    m = (np.maximum(np.maximum(diff[..., 0], diff[..., 1]), diff[..., 2]) > tolerance).astype(np.uint8)
    m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    return m.astype(bool)


class ProductIndex:
    """Descriptors of every product image, for nearest-view matching of an observed crop."""

    #: The distance scale `identify` reads these distances with (the tree passes it on).
    temperature = VISUAL_TEMPERATURE

    def __init__(self, items: Sequence[tuple[str, Sequence[np.ndarray]]], background_rgb: Sequence[int] | None = None,
                 skip_unusable: bool = False):
        """items: (name, product images) pairs; each image is (H, W, 3) uint8 RGB on a
        plain background (see `product_mask`). An unusable image (not such an array, or
        no product on its backdrop) raises PerceptionInputError; with `skip_unusable` it
        is skipped with a warning instead, and an item with no image left is left out
        (named in `left_out`), as a run must go on with a corrupt catalog image."""
        self._names: list[str] = []
        self._desc: dict[str, np.ndarray] = {}
        self.left_out: list[str] = []
        if isinstance(items, (str, bytes)) or not isinstance(items, Sequence) or len(items) == 0:
            raise PerceptionInputError("items: expected a non-empty sequence of (name, images) pairs")
        for k, entry in enumerate(items):
            if not isinstance(entry, (tuple, list)) or len(entry) != 2 or not isinstance(entry[0], str):
                raise PerceptionInputError(f"items[{k}]: expected a (name, images) pair")
            name, images = entry
            if name in self._desc:
                raise PerceptionInputError(f"items[{k}]: duplicate item name {name!r}")
            if isinstance(images, np.ndarray) and images.ndim == 3:
                images = [images]
            if len(images) == 0:
                raise PerceptionInputError(f"items[{k}] ({name!r}): expected at least one product image")
            rows = []
            for j, img in enumerate(images):
                try:
                    img = validate_color(img, name=f"items[{k}] ({name!r}) image {j}")
                    mask = product_mask(img, background_rgb)
                    if not mask.any():
                        raise PerceptionInputError(
                            f"items[{k}] ({name!r}) image {j}: no product found against the plain background"
                        )
                except PerceptionInputError as exc:
                    if not skip_unusable:
                        raise
                    log.warning("catalog item %s: product image %d unusable (%s); skipped", name, j, exc)
                    continue
                rows.append(features(img, mask))
            if not rows:  # only when skipping
                log.warning("catalog item %s: no usable product image; left out of recognition", name)
                self.left_out.append(name)
                continue
            self._names.append(name)
            self._desc[name] = np.stack(rows)
        if not self._names:
            raise PerceptionInputError("items: no item has a usable product image")

    @property
    def names(self) -> list[str]:
        return list(self._names)

    def descriptors(self, name: str) -> np.ndarray:
        """(n_views, FEATURE_LEN) descriptors of one item's product images."""
        return self._desc[name].copy()

    def distances(self, image: np.ndarray, mask: np.ndarray) -> dict[str, float]:
        """Per item, the smallest descriptor distance from the observed crop to its views."""
        f = features(image, mask)
        return {name: float(np.min(descriptor_distance(f, self._desc[name]))) for name in self._names}

    def view_distances(self, views: Sequence[CameraView], tcp_world: np.ndarray, distances: dict[str, float]) -> int:
        """The recognizer interface the tree uses (as `LearnedRecognizer`'s): `held_view_distances`."""
        return held_view_distances(self, views, tcp_world, distances)


# ------------------------------------------------------------------- decision


def held_view_distances(index: ProductIndex, views: Sequence[CameraView], tcp_world: np.ndarray,
                        distances: dict[str, float], min_pixels: int = MIN_OBJECT_PIXELS) -> int:
    """Merge the distances of the object held at `tcp_world`, seen in each view, into
    `distances` (the smallest per item); returns how many views showed it (at least
    `min_pixels` of mask, `perception.held.held_object_mask`)."""
    seen = 0
    for view in views:
        mask = held_object_mask(view, tcp_world)
        if int(mask.sum()) < min_pixels:
            continue
        seen += 1
        image, m = crop(view.color, mask)
        for name, d in index.distances(image, m).items():
            distances[name] = min(d, distances.get(name, np.inf))
    return seen


def _check_inputs(visual_distance, measured_mass, masses, mass_sigma, visual_temperature, double_pick_ratio,
                  mass_gate_sigmas, max_visual_distance):
    if not isinstance(visual_distance, Mapping):
        raise PerceptionInputError("visual_distance: expected a dict name -> distance")
    for k, d in visual_distance.items():
        if not isinstance(d, (int, float, np.floating, np.integer)) or not math.isfinite(d) or d < 0:
            raise PerceptionInputError(f"visual_distance[{k!r}]: expected a finite distance >= 0, got {d!r}")
    if masses is None:
        masses = {}
    if not isinstance(masses, Mapping):
        raise PerceptionInputError("masses: expected a dict name -> kilograms")
    for k, m in masses.items():
        if not isinstance(m, (int, float, np.floating, np.integer)) or not math.isfinite(m) or m <= 0:
            raise PerceptionInputError(f"masses[{k!r}]: expected a positive mass in kg, got {m!r}")
    if measured_mass is not None and (
        not isinstance(measured_mass, (int, float, np.floating, np.integer)) or not math.isfinite(measured_mass)
    ):
        raise PerceptionInputError(f"measured_mass: expected None or a finite mass in kg, got {measured_mass!r}")
    for name, value, ok in (
        ("mass_sigma", mass_sigma, mass_sigma > 0),
        ("visual_temperature", visual_temperature, visual_temperature > 0),
        ("double_pick_ratio", double_pick_ratio, double_pick_ratio > 1),
        ("mass_gate_sigmas", mass_gate_sigmas, mass_gate_sigmas > 0),
    ):
        if not (math.isfinite(value) and ok):
            raise PerceptionInputError(f"{name}: got {value!r}, expected a finite positive value (ratio > 1)")
    if max_visual_distance is not None and not (math.isfinite(max_visual_distance) and max_visual_distance >= 0):
        raise PerceptionInputError(f"max_visual_distance: expected None or a distance >= 0, got {max_visual_distance!r}")
    return masses


def _posterior(names: list[str], logl: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    p = np.zeros(len(names))
    if allowed.any():
        z = logl[allowed] - logl[allowed].max()
        e = np.exp(z)
        p[allowed] = e / e.sum()
    return p


def _ranked(names: list[str], p: np.ndarray) -> list[tuple[str, float]]:
    return sorted(((n, float(q)) for n, q in zip(names, p)), key=lambda t: (-t[1], t[0]))


def identify(
    visual_distance: dict[str, float],
    measured_mass: float | None,
    masses: dict[str, float] | None,
    mass_sigma: float = MASS_SIGMA,
    visual_temperature: float = VISUAL_TEMPERATURE,
    double_pick_ratio: float = DOUBLE_PICK_RATIO,
    *,
    mass_gate_sigmas: float = MASS_GATE_SIGMAS,
    max_visual_distance: float | None = None,
) -> RecognitionResult:
    """Decide which item is held from visual distances and the scale's weight delta.

    Candidates: the items in `visual_distance` (or, if it is empty, those in `masses`).
    Likelihood of item i: exp(-d_i / T) x exp(-(m - m_i)^2 / (2 sigma^2)), the weight
    term only when a measurement and masses are given (an item with no catalogue
    mass gets weight factor 1: the scale can neither support nor rule it out).
    Plausible: |m - m_i| <= mass_gate_sigmas x sigma (when weighed) and, if set,
    d_i <= max_visual_distance. The posterior is normalised over the plausible items
    and the best one is returned with its posterior as confidence.

    If weight rules out every item: when the measurement exceeds double_pick_ratio x
    the mass of the visually best item, that item is returned with `double_pick=True`
    (two or more objects came up together; confidence = its visual-only posterior);
    otherwise `name` is None. `name` is also None when no item passes the visual gate.
    """
    masses = _check_inputs(visual_distance, measured_mass, masses, mass_sigma, visual_temperature,
                           double_pick_ratio, mass_gate_sigmas, max_visual_distance)
    names = sorted(visual_distance) if visual_distance else sorted(masses)
    vd = dict(visual_distance)
    base = dict(visual_distance=vd, measured_mass=None if measured_mass is None else float(measured_mass))
    if not names:
        return RecognitionResult(name=None, confidence=0.0, candidates=[], **base)

    n = len(names)
    log_vis = np.array([-vd[k] / visual_temperature if k in vd else 0.0 for k in names])
    vis_ok = np.array([max_visual_distance is None or k not in vd or vd[k] <= max_visual_distance for k in names])
    weighed = measured_mass is not None and len(masses) > 0
    log_w = np.zeros(n)
    w_ok = np.ones(n, bool)
    if weighed:
        for i, k in enumerate(names):
            if k in masses:
                z = (float(measured_mass) - masses[k]) / mass_sigma
                log_w[i] = -0.5 * z * z
                w_ok[i] = abs(z) <= mass_gate_sigmas

    plausible = vis_ok & w_ok
    if plausible.any():
        p = _posterior(names, log_vis + log_w, plausible)
        best = int(np.argmax(p))
        return RecognitionResult(name=names[best], confidence=float(p[best]), candidates=_ranked(names, p), **base)

    # Nothing explains the evidence. Too heavy for the visually best item: a double pick.
    p_vis = _posterior(names, log_vis, vis_ok)
    if weighed and vis_ok.any():
        best = int(np.argmax(p_vis))
        k = names[best]
        if k in masses and float(measured_mass) > double_pick_ratio * masses[k]:
            return RecognitionResult(
                name=k, confidence=float(p_vis[best]), candidates=_ranked(names, p_vis), double_pick=True, **base
            )
    return RecognitionResult(name=None, confidence=0.0, candidates=_ranked(names, p_vis), **base)
