"""Square, background-free crops of an object: what the matching networks see.

Both domains are cut the same way so that the networks compare objects, not
backgrounds: the held object from a recognition view (its depth mask,
`perception.held.held_object_mask`) and the product from a catalog image (its plain
backdrop, `perception.recognition.product_mask`). Pixels outside the mask become a
neutral grey, the bounding box is padded to a square of that grey (the object's
aspect ratio is kept) and resized to `size` x `size`.
"""
from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from perception.held import crop, held_object_mask
from perception.recognition import MIN_OBJECT_PIXELS, product_mask
from perception.types import CameraView

GREY = 128


def square_crop(image: np.ndarray, mask: np.ndarray, size: int) -> np.ndarray:
    """(size, size, 3) uint8: the masked object on grey, centred, aspect kept."""
    img, m = crop(image, mask)
    img = np.where(m[..., None], img, np.uint8(GREY)).astype(np.uint8)
    h, w = m.shape
    side = max(h, w)
    out = np.full((side, side, 3), GREY, np.uint8)
    r0, c0 = (side - h) // 2, (side - w) // 2
    out[r0:r0 + h, c0:c0 + w] = img
    interp = cv2.INTER_AREA if side > size else cv2.INTER_LINEAR
    return cv2.resize(out, (size, size), interpolation=interp)


def held_crops(views: Sequence[CameraView], tcp_world: np.ndarray, size: int,
               min_pixels: int = MIN_OBJECT_PIXELS) -> list[np.ndarray]:
    """One crop per view that shows at least `min_pixels` of the held object."""
    out = []
    for view in views:
        mask = held_object_mask(view, tcp_world)
        if int(mask.sum()) >= min_pixels:
            out.append(square_crop(view.color, mask, size))
    return out


def product_crop(image: np.ndarray, size: int) -> np.ndarray | None:
    """The product cut from its plain backdrop, or None when no product is found."""
    mask = product_mask(image)
    if not mask.any():
        return None
    return square_crop(image, mask, size)
