"""Product images: each object rendered in another domain than the recognition cameras see.

The ARC 2017 recognizer matched a held object (seen by cameras in the cell) against
product images from a catalog (studio shots: plain background, canonical views, other
lighting). Here each object is rendered alone in its own pybullet client, from six
canonical directions, with light from another direction and at another resolution than
the cell's cameras, on a plain backdrop that contrasts with it (white, or dark grey for
a light object), as a studio would choose it.
"""
from __future__ import annotations

import numpy as np
from sim.pb import p

from sim.layout import CameraSpec
from sim.objects import ObjectSpec
from sim.render import render

LIGHT_BACKDROP = (255, 255, 255)
DARK_BACKDROP = (60, 60, 60)
LIGHT_OBJECT_LUMA = 0.7
VIEW_DIRECTIONS = (
    (0.0, 0.0, 1.0), (0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0),
)


def backdrop_for(color: tuple[float, float, float]) -> tuple[int, int, int]:
    luma = 0.299 * color[0] + 0.587 * color[1] + 0.114 * color[2]
    return DARK_BACKDROP if luma > LIGHT_OBJECT_LUMA else LIGHT_BACKDROP


def render_product_images(spec: ObjectSpec, size: int = 160, distance: float = 0.25) -> list[np.ndarray]:
    """Six canonical views of one object, RGB uint8 (size x size), on a plain backdrop."""
    backdrop = np.array(backdrop_for(spec.color), dtype=np.uint8)
    client = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(spec.urdf, [0, 0, 0], globalScaling=spec.scale, physicsClientId=client)
        p.changeVisualShape(body, -1, rgbaColor=[*spec.color, 1.0], physicsClientId=client)
        lo, hi = p.getAABB(body, physicsClientId=client)
        centre = (np.asarray(lo) + np.asarray(hi)) / 2
        images = []
        for d in VIEW_DIRECTIONS:
            eye = centre + distance * np.asarray(d)
            up = (0.0, 1.0, 0.0) if abs(d[1]) < 0.9 else (0.0, 0.0, 1.0)
            cam = CameraSpec(name="product", eye=tuple(eye), target=tuple(centre), up=up, width=size, height=size,
                             fx=size * 1.6, fy=size * 1.6, cx=(size - 1) / 2, cy=(size - 1) / 2, near=0.05, far=1.5)
            color, depth = render(client, cam, light_direction=(-0.5, 0.8, 0.6))
            color[depth == 0] = backdrop  # nothing behind the object: the studio backdrop
            images.append(color)
        return images
    finally:
        p.disconnect(client)
