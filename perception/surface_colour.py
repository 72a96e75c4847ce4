"""The colour of a surface patch, and whether two patches look like the same surface.

Used to remember what a porous surface looks like: after a suction attempt leaks, the
cup's spot's colour is kept, and later suction spots of that colour are doubted (one
object's material does not change across its faces, while the planner's 6 cm leak
radius only covers the spot itself). Colours are compared in CIE Lab by hue, the angle
of (a, b): shading scales lightness and chroma but keeps the hue, so a face in shadow
still matches its lit side; colours without chroma (white, grey, black) are compared by
lightness. Hues are coarse: an orange and a brown look alike, which only costs the
brown object its suction spots' rank, not its pick.
"""
from __future__ import annotations

import cv2
import numpy as np

from perception.errors import PerceptionInputError

#: Half-size of the patch (pixels): the median over a (2h+1)^2 patch ignores a stray edge pixel.
PATCH_HALF = 2
#: Two hues closer than this (degrees) are the same colour.
HUE_TOLERANCE_DEG = 10.0
#: Below this chroma a colour is grey-ish and lightness decides, within LIGHTNESS_TOLERANCE.
GREY_CHROMA = 10.0
LIGHTNESS_TOLERANCE = 20.0


def patch_colour(image: np.ndarray, pixel: tuple[int, int], half: int = PATCH_HALF) -> np.ndarray:
    """Median CIE Lab colour (L 0..100, a, b) of the patch around `pixel` = (u, v) of an RGB uint8 image."""
    if not (isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8):
        raise PerceptionInputError("image: expected an (H, W, 3) uint8 RGB array")
    u, v = int(pixel[0]), int(pixel[1])
    h, w = image.shape[:2]
    if not (0 <= u < w and 0 <= v < h):
        raise PerceptionInputError(f"pixel {pixel} is outside the {w} x {h} image")
    patch = image[max(v - half, 0): v + half + 1, max(u - half, 0): u + half + 1]
    lab = cv2.cvtColor(patch.astype(np.float32) / 255.0, cv2.COLOR_RGB2LAB).reshape(-1, 3)
    return np.median(lab, axis=0)


def same_colour(a: np.ndarray, b: np.ndarray) -> bool:
    """True if two Lab colours (patch_colour) look like the same surface."""
    chroma_a, chroma_b = float(np.hypot(a[1], a[2])), float(np.hypot(b[1], b[2]))
    if chroma_a < GREY_CHROMA and chroma_b < GREY_CHROMA:
        return abs(float(a[0]) - float(b[0])) < LIGHTNESS_TOLERANCE
    if chroma_a < GREY_CHROMA or chroma_b < GREY_CHROMA:
        return False
    turn = abs(float(np.degrees(np.arctan2(a[2], a[1]) - np.arctan2(b[2], b[1]))))
    return min(turn, 360.0 - turn) < HUE_TOLERANCE_DEG
