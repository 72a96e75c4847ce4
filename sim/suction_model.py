"""Whether a suction cup seals on a surface, and what vacuum its sensor reads.

One continuous leak model, with no level reserved for any cause of failure. The cup's
pump holds a vacuum against the air that leaks in under its lip and through the
surface, like a flow through two orifices in series:

    vacuum = max_vacuum * A_pump / (A_pump + A_leak)
    A_leak = sum over the lip of (segment length x gap) + porosity x cup area

The surface is probed with rays along the approach axis: the centre and a ring at the
lip radius. The lip's gap at each ray is its hit's distance from the plane fitted to
the ring, less what the bellows lip conforms (`lip_compliance`); a ray that misses the
object (the cup hangs over an edge) is a gap of `open_gap`; a surface tilted more than
the bellows follow (`max_normal_angle`) lifts the lip on one side. A porous material
(a mesh bag) lets `porosity` of the cup's area through, less the share of the probes
that land on its tag (`SealTag`: the paper card tied to the marbles' net seals, the net
around it does not). The cup holds the object only
when the vacuum is enough to detect a seal (`min_vacuum_kpa`), to carry its weight with
a margin (vacuum x cup area >= `pull_margin` x weight), and to resist the torque of the
weight about the cup (centre of mass off its axis) up to `torque_capacity` at full
vacuum. A porous surface, an edge, a tilt and a rough surface all give a lower vacuum
by degrees, and overlap: the level says how much air leaks, not why
(docs/sensor-models.md).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sim.hinged import body_com
from sim.pb import p

GRAVITY = 9.81


@dataclass(frozen=True)
class CupSpec:
    radius: float = 0.012  # lip radius, metres (a 24 mm bellows cup)
    max_vacuum_kpa: float = 60.0  # against a perfect seal
    pump_area: float = 8e-6  # m^2: the pump's flow as an equivalent orifice
    lip_compliance: float = 0.0015  # metres of unevenness the bellows lip conforms to
    open_gap: float = 0.006  # metres: the lip over an edge, in the air
    max_normal_angle: float = np.deg2rad(30.0)  # tilt the bellows follow
    porosity: float = 0.12  # open share of a porous surface under the cup
    min_vacuum_kpa: float = 15.0  # the controller detects a seal above this
    pull_margin: float = 1.5  # vacuum force / weight needed to lift
    torque_capacity: float = 0.35  # N*m the seal holds at full vacuum before peeling
    rim_rays: int = 12

    @property
    def area(self) -> float:
        return float(np.pi * self.radius**2)

    def vacuum_for(self, leak_area: float) -> float:
        """kPa the pump holds against `leak_area` m^2 of leaks."""
        return self.max_vacuum_kpa * self.pump_area / (self.pump_area + max(0.0, leak_area))

    @property
    def open_vacuum_kpa(self) -> float:
        """What the sensor reads with nothing under the cup (the cup's own opening leaks)."""
        return self.vacuum_for(self.area)


@dataclass(frozen=True)
class SealTag:
    """A sealable card on a porous item: a convex polygon on one flat face of its mesh, in
    the body's frame (metres): the face is the plane z = `face_z`, the polygon its (x, y)
    corners in order. A probe within `depth_tolerance` of that plane and inside the
    polygon lands on the card."""

    polygon: tuple[tuple[float, float], ...]
    face_z: float
    depth_tolerance: float = 0.005

    def covers(self, local_points: np.ndarray) -> np.ndarray:
        """Which of the (N, 3) points in the body's frame lie on the card."""
        pts = np.asarray(local_points, dtype=float).reshape(-1, 3)
        poly = np.asarray(self.polygon, dtype=float)
        on_face = np.abs(pts[:, 2] - self.face_z) <= self.depth_tolerance
        centre = poly.mean(axis=0)
        inside = np.ones(len(pts), dtype=bool)
        for a, b in zip(poly, np.roll(poly, -1, axis=0)):  # convex: on the centre's side of every edge
            edge = b - a
            side = edge[0] * (centre[1] - a[1]) - edge[1] * (centre[0] - a[0])
            inside &= (edge[0] * (pts[:, 1] - a[1]) - edge[1] * (pts[:, 0] - a[0])) * side >= 0
        return on_face & inside

    def scaled(self, factor: float) -> "SealTag":
        return SealTag(tuple((x * factor, y * factor) for x, y in self.polygon), self.face_z * factor,
                       self.depth_tolerance)


@dataclass(frozen=True)
class SealResult:
    sealed: bool
    vacuum_kpa: float  # the physical vacuum under the cup (the sensor adds its noise)
    reason: str  # for tests and data labels, never for a sensor: "ok" or the largest cause
    normal_angle: float = 0.0
    lip_deviation: float = 0.0
    torque: float = 0.0
    leak_area: float = 0.0  # m^2


def _perpendicular_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def evaluate_seal(client: int, body: int, contact_point: np.ndarray, approach: np.ndarray,
                  mass: float, porous: bool, cup: CupSpec = CupSpec(), tag: SealTag | None = None) -> SealResult:
    """Probe the surface of `body` around `contact_point`, the cup moving along `approach`;
    a porous body leaks through all of the cup's area but what its `tag` covers."""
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
        return SealResult(False, cup.open_vacuum_kpa, "no-contact", leak_area=cup.area)
    normal = np.asarray(centre[4], dtype=float)
    angle = float(np.arccos(np.clip(np.dot(normal, -a), -1.0, 1.0)))
    on_body = [h[0] == body for h in hits[1:]]
    points = np.array([h[3] for h, ok in zip(hits[1:], on_body) if ok] + [centre[3]])
    gaps = np.full(cup.rim_rays, cup.open_gap)
    deviation = 0.0
    if len(points) >= 4:
        centroid = points.mean(axis=0)
        _, _, vt = np.linalg.svd(points - centroid)
        plane_normal = vt[2]
        dist = np.abs((points[:-1] - centroid) @ plane_normal)
        deviation = float(dist.max()) if len(dist) else 0.0
        gaps[np.asarray(on_body)] = np.maximum(0.0, dist - cup.lip_compliance)
        angle = max(angle, float(np.arccos(np.clip(abs(plane_normal @ a), -1.0, 1.0))))
    if angle > cup.max_normal_angle:  # the lip lifts on one side: half of it, on average
        gaps = gaps + cup.radius * (np.tan(min(angle, 1.4)) - np.tan(cup.max_normal_angle)) / 2
    gaps = np.minimum(gaps, cup.open_gap)
    segment = 2 * np.pi * cup.radius / cup.rim_rays
    lip_leak = float(np.sum(segment * gaps))
    porous_leak = cup.porosity * cup.area * _porous_share(client, body, hits, tag) if porous else 0.0
    leak = lip_leak + porous_leak
    vacuum = cup.vacuum_for(leak)
    com = body_com(client, body)
    lever_vec = com - np.asarray(contact_point)
    g = np.array([0.0, 0.0, -1.0])
    weight = mass * GRAVITY
    torque = float(np.linalg.norm(np.cross(lever_vec, weight * g)))
    capacity = cup.torque_capacity * vacuum / cup.max_vacuum_kpa
    holds = (vacuum >= cup.min_vacuum_kpa and vacuum * 1000.0 * cup.area >= cup.pull_margin * weight
             and torque <= capacity)
    reason = "ok" if holds else _largest_cause(porous_leak, not all(on_body), angle > cup.max_normal_angle,
                                               lip_leak, vacuum, cup, torque > capacity)
    return SealResult(holds, vacuum, reason, angle, deviation, torque, leak)


def _porous_share(client: int, body: int, hits, tag: SealTag | None) -> float:
    """The share of the cup's probes (centre and lip) not on `tag`: all of them without one."""
    if tag is None:
        return 1.0
    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
    rot = np.asarray(p.getMatrixFromQuaternion(orn), dtype=float).reshape(3, 3)
    points = np.array([h[3] for h in hits if h[0] == body], dtype=float).reshape(-1, 3)
    on_tag = int(tag.covers((points - np.asarray(pos)) @ rot).sum())
    return 1.0 - on_tag / len(hits)


def _largest_cause(porous_leak: float, edge: bool, tilted: bool, lip_leak: float, vacuum: float, cup: CupSpec,
                   peels: bool) -> str:
    if vacuum >= cup.min_vacuum_kpa:
        return "torque" if peels else "weight"
    if edge:
        return "edge"
    if tilted:
        return "angle"
    if porous_leak > 0 and lip_leak < porous_leak:
        return "porous"
    return "rough"
