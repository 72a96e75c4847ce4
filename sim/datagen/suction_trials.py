"""Suction labels by trying: put the sim suction cup on a pixel's surface, lift, look.

A trial at pixel (u, v) of a view: the camera ray through the pixel meets the first
object surface (point and normal of its collision shape); the tool is put 6 cm back
along that normal, aimed along it, and makes a guarded approach until contact; vacuum
on (the seal model, `sim.suction_model`); then a 5 cm lift straight up. Good when the
object the pixel shows comes up with the cup. Bad otherwise, with a reason: the seal
model's ("porous", "angle", "edge", "rough", "torque", "no-contact"), "blocked" (the
tool cannot even start its approach there: it would be inside something), "other-object"
(the cup met and sealed on another object first), "dropped" (came loose on the lift).

Pixels are sampled without looking at any prediction: a grid of stride 2r + 1 with a
random offset, kept where the segmentation shows an object, then a random subset.
Every trial starts from the settled scene (pybullet restoreState).

Dense labels (`seal_labels`): the seal model alone evaluated every `stride` pixels over
the whole view (no approach, no lift), so that whatever pixel a method ranks first has a
label: the ARC format again (0 bad, 128 good, 255 neither); the bin itself is bad (the
cup picks nothing there), a pixel without a depth reading neither.
They say what the cup's lip makes of the surface, not whether the tool could get there
or the object would stay on it; the trials above say that, where they were made.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.datagen.scene import Capture, Scene, cast, pixel_rays
from sim.pb import p
from sim.suction_model import evaluate_seal

#: Approach: start this far back along the surface normal, aim this far past the surface.
STANDOFF = 0.06
OVERSHOOT = 0.02
SPEED = 0.5  # m/s: 2 mm per physics step
LIFT = 0.05
LIFT_SPEED = 1.0  # the sealed object is carried rigidly: a faster lift changes nothing but the step count
#: Label image values (the ARC convention, as perception.metrics).
BAD, GOOD, UNLABELLED = 0, 128, 255


@dataclass(frozen=True)
class SuctionTrial:
    view: int  # index of the capture in the scene
    pixel: tuple[int, int]  # (u, v)
    body: int  # the object the pixel's ray meets
    point: np.ndarray  # world surface point
    normal: np.ndarray  # world unit normal, out of the object
    good: bool
    reason: str


def axis_orientation(axis: np.ndarray) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) turning the tool's +z onto `axis` (its approach direction)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    c = float(a[2])
    if c < -1.0 + 1e-9:  # straight down: half a turn about x
        return (1.0, 0.0, 0.0, 0.0)
    v = np.cross([0.0, 0.0, 1.0], a)
    q = np.array([v[0], v[1], v[2], 1.0 + c])
    q /= np.linalg.norm(q)
    return tuple(float(x) for x in q)  # type: ignore[return-value]


def try_suction(scene: Scene, body: int, point: np.ndarray, normal: np.ndarray) -> tuple[bool, str]:
    """One suction attempt on `body` at `point`, approaching against `normal`; -> (good, reason)."""
    world = scene.world
    p.restoreState(scene.state, physicsClientId=world.client)
    e = world.effector
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    axis = -n
    q = axis_orientation(axis)
    e.teleport(np.asarray(point) - STANDOFF * axis, q)
    try:
        out = e.move(np.asarray(point) + OVERSHOOT * axis, q, SPEED, True, world.obstacles())
        if out.hit and out.travelled <= 0.0:
            return False, "blocked"
        seal = e.activate_suction(world.masses(), world.porous(), world.seal_tags())
        if not seal.sealed:
            return False, seal.reason
        if e.held != body:
            return False, "other-object"
        z0 = _z(world.client, body)
        e.move(e.position + np.array([0.0, 0.0, LIFT]), e.orientation, LIFT_SPEED, False, world.obstacles())
        if e.held == body and _z(world.client, body) - z0 > 0.5 * LIFT:
            return True, "ok"
        return False, "dropped"
    finally:
        e.release()


def _z(client: int, body: int) -> float:
    return float(p.getBasePositionAndOrientation(body, physicsClientId=client)[0][2])


def sample_pixels(capture: Capture, bodies: set[int], n: int, stride: int, rng: np.random.Generator) -> np.ndarray:
    """(k, 2) pixels (u, v), k <= n: a random subset of a stride grid's pixels that show an object."""
    seg, depth = capture.segmentation, capture.depth
    h, w = seg.shape
    ou, ov = (int(x) for x in rng.integers(0, stride, size=2))
    vs, us = np.mgrid[ov:h:stride, ou:w:stride]
    us, vs = us.ravel(), vs.ravel()
    ok = np.flatnonzero(np.isin(seg[vs, us], list(bodies)) & (depth[vs, us] > 0))
    pick = rng.choice(ok, size=min(int(n), ok.size), replace=False) if ok.size else ok
    return np.stack([us[pick], vs[pick]], axis=1)


def run_suction_trials(scene: Scene, view: int, n: int, stride: int, rng: np.random.Generator) -> list[SuctionTrial]:
    """`n` trials (fewer if the view shows fewer object pixels on the grid) on one view."""
    capture = scene.captures[view]
    bodies = scene.object_bodies()
    pixels = sample_pixels(capture, bodies, n, stride, rng)
    if len(pixels) == 0:
        return []
    p.restoreState(scene.state, physicsClientId=scene.world.client)  # rays on the settled scene, not the last try's
    starts, ends = pixel_rays(capture.spec, pixels)
    hit, points, normals = cast(scene.world.client, starts, ends)
    trials = []
    for (u, v), body, point, normal in zip(pixels, hit, points, normals):
        if body not in bodies:  # the ray meets no object's collision shape here: nothing to try
            continue
        good, reason = try_suction(scene, int(body), point, normal)
        trials.append(SuctionTrial(view, (int(u), int(v)), int(body), point, normal, good, reason))
    return trials


def label_image(capture: Capture, trials: list[SuctionTrial], radius: int) -> np.ndarray:
    """(H, W) uint8 label: each trial's verdict on the pixels within `radius` of it that show
    the same object (the segmentation); 255 elsewhere."""
    seg = capture.segmentation
    h, w = seg.shape
    label = np.full((h, w), UNLABELLED, np.uint8)
    r = int(radius)
    dv, du = np.mgrid[-r:r + 1, -r:r + 1]
    disc = du**2 + dv**2 <= r * r
    du, dv = du[disc], dv[disc]
    for t in trials:
        u, v = t.pixel
        uu, vv = u + du, v + dv
        inside = (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
        uu, vv = uu[inside], vv[inside]
        same = seg[vv, uu] == seg[v, u]
        label[vv[same], uu[same]] = GOOD if t.good else BAD
    return label


def seal_labels(scene: Scene, view: int, stride: int) -> np.ndarray:
    """(H, W) uint8 label of one view from the seal model at every `stride`-th pixel (the grid
    offset by half a stride): each verdict painted on its stride x stride cell where that
    cell shows the same object. What is no object (the bin's floor and walls) is bad: the
    cup picks nothing there. 255 where there is no depth reading, and on object pixels no
    grid verdict reached."""
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    capture = scene.captures[view]
    seg, depth = capture.segmentation, capture.depth
    h, w = seg.shape
    bodies = scene.object_bodies()
    on_object = np.isin(seg, list(bodies))
    label = np.where(~on_object & (depth > 0), BAD, UNLABELLED).astype(np.uint8)
    half = stride // 2
    vs, us = np.mgrid[half:h:stride, half:w:stride]
    us, vs = us.ravel(), vs.ravel()
    keep = np.isin(seg[vs, us], list(bodies)) & (depth[vs, us] > 0)
    pixels = np.stack([us[keep], vs[keep]], axis=1)
    if len(pixels) == 0:
        return label
    world = scene.world
    p.restoreState(scene.state, physicsClientId=world.client)
    world.effector.teleport(np.array([0.0, 0.0, 50.0]), (1.0, 0.0, 0.0, 0.0))  # no tool in the rays' way
    masses, porous, tags = world.masses(), world.porous(), world.seal_tags()
    starts, ends = pixel_rays(capture.spec, pixels)
    hit, points, normals = cast(world.client, starts, ends)
    try:
        for (u, v), body, point, normal in zip(pixels, hit, points, normals):
            body = int(body)
            if body not in bodies:
                continue
            seal = evaluate_seal(world.client, body, point, -np.asarray(normal, dtype=float), masses[body],
                                 porous[body], world.effector.cup, tags.get(body))
            v0, u0 = max(0, v - half), max(0, u - half)
            cell = seg[v0:v0 + stride, u0:u0 + stride] == seg[v, u]
            patch = label[v0:v0 + stride, u0:u0 + stride]
            patch[cell] = GOOD if seal.sealed else BAD
    finally:
        p.restoreState(scene.state, physicsClientId=world.client)
    return label
