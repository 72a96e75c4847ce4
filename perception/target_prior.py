"""Where in a bin image the wanted items probably are: colour back-projection of their product images.

The pick task knows which items it wants from a bin but, grasping first, recognizes
an object only once it is held. To pick a target sooner, the paper's system prefers
proposals on or near the target objects. This is the training-free way to say where
those are: a hue x saturation histogram of the targets' product images (object pixels
only, `recognition.product_mask`), back-projected onto the bin image (cv2.calcBackProject),
blurred a little so a proposal near a target's pixels counts too, and scaled to [0, 1].
Achromatic pixels (low saturation or value), whose hue is noise, get no evidence.
"""
from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from perception.errors import PerceptionInputError
from perception.geometry import validate_color
from perception.recognition import product_mask

HUE_BINS = 30  # OpenCV hue runs 0..179
SAT_BINS = 8
MIN_SATURATION = 40  # 0..255: below this a pixel's hue is not trusted
MIN_VALUE = 40
BLUR_SIGMA_PX = 6.0


def _chromatic(hsv: np.ndarray) -> np.ndarray:
    return ((hsv[..., 1] >= MIN_SATURATION) & (hsv[..., 2] >= MIN_VALUE)).astype(np.uint8)


def target_histogram(product_images: Sequence[np.ndarray]) -> np.ndarray:
    """Normalised hue x saturation histogram (float32, max 1) of the products' object pixels."""
    if len(product_images) == 0:
        raise PerceptionInputError("product_images: expected at least one image of the targets")
    hist = np.zeros((HUE_BINS, SAT_BINS), np.float32)
    for i, image in enumerate(product_images):
        image = validate_color(image, name=f"product_images[{i}]")
        hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
        mask = (product_mask(image).astype(np.uint8) & _chromatic(hsv))
        hist += cv2.calcHist([hsv], [0, 1], mask, [HUE_BINS, SAT_BINS], [0, 180, 0, 256])
    peak = float(hist.max())
    return hist / peak if peak > 0 else hist


def target_likelihood(color: np.ndarray, hist: np.ndarray, blur_sigma_px: float = BLUR_SIGMA_PX) -> np.ndarray:
    """(H, W) float32 in [0, 1]: how much each pixel (and its surroundings) looks like a target."""
    color = validate_color(color, name="color")
    hist = np.asarray(hist, dtype=np.float32)
    if hist.shape != (HUE_BINS, SAT_BINS) or not np.isfinite(hist).all():
        raise PerceptionInputError(f"hist: expected a ({HUE_BINS}, {SAT_BINS}) finite histogram, got {hist.shape}")
    if not (np.isfinite(blur_sigma_px) and blur_sigma_px >= 0):
        raise PerceptionInputError(f"blur_sigma_px: expected a non-negative number, got {blur_sigma_px}")
    hsv = cv2.cvtColor(color, cv2.COLOR_RGB2HSV)
    back = cv2.calcBackProject([hsv], [0, 1], hist, [0, 180, 0, 256], scale=1.0)
    back = back.astype(np.float32) * _chromatic(hsv)
    if blur_sigma_px > 0:
        # a max filter first, so that a proposal next to the target's pixels is not diluted away
        k = max(3, int(round(blur_sigma_px)) | 1)
        back = cv2.GaussianBlur(cv2.dilate(back, np.ones((k, k), np.uint8)), (0, 0), blur_sigma_px)
    peak = float(back.max())
    return np.clip(back / peak, 0.0, 1.0) if peak > 0 else back
