"""Product images: each object rendered in another domain than the recognition cameras see.

The ARC 2017 recognizer matched a held object (seen by cameras in the cell) against
product images from a catalog (studio shots: plain background, canonical views, other
lighting). Here each object is rendered alone in its own pybullet client, from six
canonical directions, with light from another direction and at another resolution than
the cell's cameras, on a plain backdrop that contrasts with it (white, or dark grey for
a light object), as a studio would choose it.
"""
from __future__ import annotations

import os
from contextlib import contextmanager

import numpy as np
from sim.pb import p

import cv2

from sim.layout import CameraSpec
from sim.objects import ObjectSpec
from sim.render import render
from sim.hinged import body_aabb
from sim.world import apply_look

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
    with _alone(spec) as (client, centre, _):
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


@contextmanager
def _alone(spec: ObjectSpec):
    """The object alone in a pybullet client of its own: (client, its box's centre, half
    the box's diagonal)."""
    client = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(spec.urdf, [0, 0, 0], globalScaling=spec.scale, physicsClientId=client)
        apply_look(client, body, spec, {})
        lo, hi = body_aabb(client, body)
        yield client, (lo + hi) / 2, float(np.linalg.norm(hi - lo)) / 2
    finally:
        p.disconnect(client)


#: The studio's domain, unlike the recognition station's: a longer lens, light from the
#: side, a white sweep, a warm white balance and JPEG compression.
STUDIO_VIEWS = ((0.0, -0.45, 1.0), (0.0, 0.45, 1.0), (0.9, 0.0, 0.5), (-0.9, 0.0, 0.5), (0.0, 0.0, -1.0))
STUDIO_WHITE_BALANCE = (1.06, 1.0, 0.88)
STUDIO_JPEG_QUALITY = 70
STUDIO_BACKDROP = (245, 245, 245)


def product_photo(path: str, size: int = 160) -> np.ndarray:
    """A real product photo (the ARC items' `top.jpg`, on black), squared and resized, RGB."""
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{path}: not a readable image")
    h, w = img.shape[:2]
    side = max(h, w)
    pad = np.zeros((side, side, 3), dtype=np.uint8)
    pad[(side - h) // 2:(side - h) // 2 + h, (side - w) // 2:(side - w) // 2 + w] = img
    return cv2.cvtColor(cv2.resize(pad, (size, size), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)


#: Bump when the studio's look changes: cached images are then made again.
STUDIO_VERSION = 1


def studio_images(spec: ObjectSpec, size: int = 160, cache: bool = True) -> list[np.ndarray]:
    """A product's catalog images: its real photo (if it has one) and studio renders.

    The renders are in another domain than the cell's recognition cameras: a narrow
    lens from further away, light from the upper left, a white sweep, a warm white
    balance and JPEG artefacts. With `cache`, they are kept beside the item's URDF (the
    prepared assets' folder), so a run does not render the whole catalog again.
    """
    path = os.path.join(os.path.dirname(spec.urdf), f"studio-{size}-v{STUDIO_VERSION}.npz")
    if cache and os.path.exists(path):
        with np.load(path) as data:
            return list(data["images"])
    images = _studio_images(spec, size)
    if cache:
        tmp = f"{path}.{os.getpid()}.tmp.npz"
        np.savez_compressed(tmp, images=np.stack(images))
        os.replace(tmp, path)
    return images


def _studio_images(spec: ObjectSpec, size: int) -> list[np.ndarray]:
    images = [product_photo(spec.photo, size)] if spec.photo else []
    with _alone(spec) as (client, centre, radius):
        f = size * 3.2
        distance = 1.15 * radius * f / (size / 2)  # the object fills most of the frame
        for d in STUDIO_VIEWS:
            d = np.asarray(d) / np.linalg.norm(d)
            eye = centre + distance * d
            up = (0.0, 1.0, 0.0) if abs(d[1]) < 0.9 and abs(d[2]) > 0.9 else (0.0, 0.0, 1.0)
            cam = CameraSpec(name="studio", eye=tuple(eye), target=tuple(centre), up=up, width=size, height=size,
                             fx=f, fy=f, cx=(size - 1) / 2, cy=(size - 1) / 2, near=0.05, far=distance + 2 * radius + 1)
            color, depth = render(client, cam, light_direction=(-0.8, 0.5, 0.7))
            color[depth == 0] = STUDIO_BACKDROP
            balanced = np.clip(color.astype(np.float32) * np.asarray(STUDIO_WHITE_BALANCE, np.float32), 0, 255)
            ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(balanced.astype(np.uint8), cv2.COLOR_RGB2BGR),
                                   [cv2.IMWRITE_JPEG_QUALITY, STUDIO_JPEG_QUALITY])
            images.append(cv2.cvtColor(cv2.imdecode(jpg, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB))
        return images
