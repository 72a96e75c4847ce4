"""Whether a suction cup seals on a surface, and how strongly.

Not "any contact sticks": a seal needs (1) the surface normal near the cup's axis,
(2) a surface flat enough under the cup's lip that no ray around the rim leaks past
the object's edge or into a step, (3) the torque of the object's weight about the cup
(gravity acting at the centre of mass, off the cup's axis) below what the vacuum
holds, (4) a non-porous material. The surface is probed with rays along the approach
axis: the centre and a ring at the lip radius.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sim.pb import p

GRAVITY = 9.81


@dataclass(frozen=True)
class CupSpec:
    radius: float = 0.012  # lip radius, metres (a 24 mm bellows cup)
    max_vacuum_kpa: float = 60.0
    max_normal_angle: float = np.deg2rad(30.0)  # bellows compliance
    max_lip_deviation: float = 0.004  # metres off the fitted plane around the rim
    torque_capacity: float = 0.35  # N*m the seal holds before peeling
    rim_rays: int = 12

    @property
    def area(self) -> float:
        return float(np.pi * self.radius**2)


@dataclass(frozen=True)
class SealResult:
    sealed: bool
    vacuum_kpa: float
    reason: str  # "ok" or why it failed: "porous", "angle", "edge", "rough", "torque", "no-contact"
    normal_angle: float = 0.0
    lip_deviation: float = 0.0
    torque: float = 0.0


def _perpendicular_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def evaluate_seal(client: int, body: int, contact_point: np.ndarray, approach: np.ndarray,
                  mass: float, porous: bool, cup: CupSpec = CupSpec()) -> SealResult:
    """Probe the surface of `body` around `contact_point`, the cup moving along `approach`."""
    a = np.asarray(approach, dtype=float)
    a /= np.linalg.norm(a)
    e1, e2 = _perpendicular_basis(a)
    angles = np.linspace(0.0, 2 * np.pi, cup.rim_rays, endpoint=False)
    offsets = [np.zeros(3)] + [cup.radius * (np.cos(t) * e1 + np.sin(t) * e2) for t in angles]
    starts = [contact_point + o - 0.05 * a for o in offsets]
    ends = [s + 0.1 * a for s in starts]
    hits = p.rayTestBatch(starts, ends, physicsClientId=client)
    centre = hits[0]
    if centre[0] != body:
        return SealResult(False, 0.0, "no-contact")
    normal = np.asarray(centre[4], dtype=float)
    angle = float(np.arccos(np.clip(np.dot(normal, -a), -1.0, 1.0)))
    rim = hits[1:]
    if any(h[0] != body for h in rim):
        return SealResult(False, 0.0, "edge", angle)
    points = np.array([h[3] for h in rim])
    centroid = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centroid)
    plane_normal = vt[2]
    deviation = float(np.max(np.abs((points - centroid) @ plane_normal)))
    rim_angle = float(np.arccos(np.clip(abs(plane_normal @ a), -1.0, 1.0)))
    angle = max(angle, rim_angle)
    com = np.asarray(p.getBasePositionAndOrientation(body, physicsClientId=client)[0])
    lever_vec = com - np.asarray(contact_point)
    g = np.array([0.0, 0.0, -1.0])
    torque = float(np.linalg.norm(np.cross(lever_vec, mass * GRAVITY * g)))
    if porous:
        return SealResult(False, 0.1 * cup.max_vacuum_kpa, "porous", angle, deviation, torque)
    if angle > cup.max_normal_angle:
        return SealResult(False, 0.05 * cup.max_vacuum_kpa, "angle", angle, deviation, torque)
    if deviation > cup.max_lip_deviation:
        return SealResult(False, 0.2 * cup.max_vacuum_kpa, "rough", angle, deviation, torque)
    quality = 1.0 - 0.5 * deviation / cup.max_lip_deviation - 0.3 * angle / cup.max_normal_angle
    vacuum = cup.max_vacuum_kpa * float(np.clip(quality, 0.0, 1.0))
    capacity = cup.torque_capacity * vacuum / cup.max_vacuum_kpa
    if torque > capacity:
        return SealResult(False, vacuum, "torque", angle, deviation, torque)
    return SealResult(True, vacuum, "ok", angle, deviation, torque)
