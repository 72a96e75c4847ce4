"""A floating end-effector with a suction cup, moved kinematically.

The tool frame's origin is the cup's lip (the tool centre point) and its +z axis the
approach direction, out of the cup towards the object, as industrial tool frames are.
Motion is a straight line at a given speed, one physics step per increment, so other
objects react and sim time advances as the real move would take. A guarded move stops
at the first contact of the tool (or of the object it holds) with anything else.
A held object is carried rigidly until released (a hinged item, `sim.hinged`, by the
piece the cup sealed on, through a constraint as strong as the seal; its other pieces
hang, and a piece dragged off the cup has pulled off). Being placed, not pushed, it is a
body of unbounded force to what it presses: Bullet frees an object squeezed between
it and a wall or the floor with an impulse that shot a 34 g pair of gloves out of the
tote at 3.5 m/s during a slow lift. What the held object touches is slowed after each
step to `PUSHED_SPEED_FACTOR` times the tool's speed (at least `PUSHED_MIN_SPEED`), as
fast as something pushed by it can go.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.hinged import link_pose, links, still
from sim.motion_profile import fractions
from sim.pb import p, run_to_end

from sim.suction_model import CupSpec, SealResult, SealTag, evaluate_seal

CUP_LENGTH = 0.04
ROD_LENGTH = 0.30
ROD_RADIUS = 0.012
CONTACT_MARGIN = 0.0005
#: How far (metres) the cup may move from where its vacuum went on and still press on that surface.
PRESSED_TOLERANCE = 0.003
#: A hinged item's held piece this far (metres) from where the cup holds it has pulled off ...
PULLED_OFF_M = 0.02
#: ... beyond this many of the cup's steps: the constraint trails a moving cup by about four
#: (1.7 cm at 1 m/s: lifts at travel speed "pulled off" cloths that nothing held back).
TRAIL_STEPS = 6
#: What the held object touches moves at most this many times the tool's speed ...
PUSHED_SPEED_FACTOR = 2.0
#: ... or this many m/s, whichever is more (a nudge, a topple, a short slide).
PUSHED_MIN_SPEED = 0.3


@dataclass(frozen=True)
class MoveOutcome:
    position: np.ndarray
    orientation: np.ndarray
    hit: bool
    hit_body: int | None
    travelled: float
    steps: int


def slerp(q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
    d = float(np.dot(q0, q1))
    if d < 0.0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + t * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = np.arccos(d)
    return (np.sin((1 - t) * theta) * q0 + np.sin(t * theta) * q1) / np.sin(theta)


class Effector:
    def __init__(self, client: int, time_step: float, cup: CupSpec = CupSpec(),
                 start: tuple[float, float, float] = (0.0, 0.0, 0.6)) -> None:
        self.client = client
        self.time_step = time_step
        self.cup = cup
        cup_col = p.createCollisionShape(p.GEOM_CYLINDER, radius=cup.radius, height=CUP_LENGTH,
                                         collisionFramePosition=[0, 0, -CUP_LENGTH / 2], physicsClientId=client)
        cup_vis = p.createVisualShape(p.GEOM_CYLINDER, radius=cup.radius, length=CUP_LENGTH,
                                      visualFramePosition=[0, 0, -CUP_LENGTH / 2], rgbaColor=[0.15, 0.15, 0.15, 1],
                                      physicsClientId=client)
        self.body = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=cup_col, baseVisualShapeIndex=cup_vis,
                                      basePosition=start, baseOrientation=[1, 0, 0, 0], physicsClientId=client)
        rod_col = p.createCollisionShape(p.GEOM_CYLINDER, radius=ROD_RADIUS, height=ROD_LENGTH,
                                         collisionFramePosition=[0, 0, -CUP_LENGTH - ROD_LENGTH / 2],
                                         physicsClientId=client)
        rod_vis = p.createVisualShape(p.GEOM_CYLINDER, radius=ROD_RADIUS, length=ROD_LENGTH,
                                      visualFramePosition=[0, 0, -CUP_LENGTH - ROD_LENGTH / 2],
                                      rgbaColor=[0.3, 0.3, 0.32, 1], physicsClientId=client)
        self.rod = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=rod_col, baseVisualShapeIndex=rod_vis,
                                     basePosition=start, baseOrientation=[1, 0, 0, 0], physicsClientId=client)
        self.position = np.asarray(start, dtype=float)
        self.orientation = np.array([1.0, 0.0, 0.0, 0.0])
        self.held: int | None = None
        self.last_held: int | None = None
        self._held_offset: tuple = ((0, 0, 0), (0, 0, 0, 1))
        #: A hinged item (sim.hinged) is held by the piece the cup sealed on, through a fixed
        #: constraint of the seal's pull: placed each step, the whole body would move as one
        #: and the other pieces could not sag.
        self._held_link = -1
        self._held_constraint: int | None = None
        self._link_under_cup = -1
        self.suction_on = False
        self.last_seal = SealResult(False, 0.0, "off")
        self._sealed_at: np.ndarray | None = None  # where the cup was when its vacuum went on
        self.steps = 0

    # -- geometry -------------------------------------------------------------------
    def axis(self) -> np.ndarray:
        """World direction of the tool's +z (the approach direction)."""
        m = np.asarray(p.getMatrixFromQuaternion(self.orientation.tolist())).reshape(3, 3)
        return m[:, 2]

    def _place(self, position: np.ndarray, orientation: np.ndarray) -> None:
        pos, orn = position.tolist(), orientation.tolist()
        p.resetBasePositionAndOrientation(self.body, pos, orn, physicsClientId=self.client)
        p.resetBasePositionAndOrientation(self.rod, pos, orn, physicsClientId=self.client)
        if self.held is not None:
            obj_pos, obj_orn = p.multiplyTransforms(pos, orn, *self._held_offset)
            if self._held_constraint is not None and self._pulled_off(float(np.linalg.norm(position - self.position))):
                still(self.client, self._let_go())
            elif self._held_constraint is not None:
                p.changeConstraint(self._held_constraint, obj_pos, obj_orn, maxForce=self._held_pull(),
                                   physicsClientId=self.client)
            else:
                p.resetBasePositionAndOrientation(self.held, obj_pos, obj_orn, physicsClientId=self.client)
                p.resetBaseVelocity(self.held, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)
        self.position, self.orientation = position, orientation

    def hold_still(self) -> None:
        """Put the held object back where the cup carries it (after a physics step in which
        the tool stood still: gravity does not pull it off a rigid grip)."""
        if self.held is not None:
            self._place(self.position, self.orientation)

    def teleport(self, position, orientation) -> None:
        """Put the tool somewhere at once (a tool change, parking): no physics on the way."""
        self._place(np.asarray(position, dtype=float), np.asarray(orientation, dtype=float))

    def _touching(self, others: list[int]) -> int | None:
        movers = [self.body, self.rod] + ([self.held] if self.held is not None else [])
        for other in others:
            if other in movers:
                continue
            for mover in movers:
                if p.getClosestPoints(mover, other, CONTACT_MARGIN, physicsClientId=self.client):
                    return other
        return None

    # -- motion ---------------------------------------------------------------------
    def move(self, position, orientation, speed: float, guarded: bool, obstacles: list[int],
             max_steps: int = 20000) -> MoveOutcome:
        """Straight-line move at `speed` m/s; `guarded` stops at the first contact."""
        return run_to_end(self.move_steps(position, orientation, speed, guarded, obstacles, max_steps))

    def move_steps(self, position, orientation, speed: float, guarded: bool, obstacles: list[int],
                   max_steps: int = 20000, accel: float | None = None):
        """`move` as a step routine: yields the step's seconds after each physics step,
        returns the MoveOutcome; closed early, the tool stays where that step left it."""
        start_p, start_q = self.position.copy(), self.orientation.copy()
        goal_p = np.asarray(position, dtype=float)
        goal_q = np.asarray(orientation, dtype=float)
        goal_q = goal_q / np.linalg.norm(goal_q)
        dist = float(np.linalg.norm(goal_p - start_p))
        rot = 2 * np.arccos(min(1.0, abs(float(np.dot(start_q, goal_q)))))
        profile = fractions(dist, rot, speed, self.time_step, accel, max_steps=max_steps)
        taken = 0
        for i, t in enumerate(profile, start=1):
            pos = start_p + t * (goal_p - start_p)
            q = slerp(start_q, goal_q, t)
            prev_p, prev_q = self.position, self.orientation
            self._place(pos, q)
            p.stepSimulation(physicsClientId=self.client)
            self._slow_what_is_pushed(float(np.linalg.norm(pos - prev_p)) / self.time_step)
            self.steps += 1
            taken = i
            yield self.time_step
            if guarded:
                hit = self._touching(obstacles)
                if hit is not None:
                    # back off to the last free increment plus the margin: resting on contact
                    self._place(prev_p, prev_q)
                    travelled = float(np.linalg.norm(prev_p - start_p))
                    return MoveOutcome(prev_p.copy(), prev_q.copy(), True, hit, travelled, taken)
        return MoveOutcome(self.position.copy(), self.orientation.copy(), False, None,
                           float(np.linalg.norm(self.position - start_p)), taken)

    def _slow_what_is_pushed(self, tool_speed: float) -> None:
        """Bodies touching the held object move no faster than it can push them (see the
        module's docstring)."""
        if self.held is None:
            return
        cap = max(PUSHED_SPEED_FACTOR * tool_speed, PUSHED_MIN_SPEED)
        seen = {self.body, self.rod}
        for contact in p.getContactPoints(bodyA=self.held, physicsClientId=self.client):
            other = contact[2]
            if other in seen:
                continue
            seen.add(other)
            linear, angular = p.getBaseVelocity(other, physicsClientId=self.client)
            speed = float(np.linalg.norm(linear))
            if speed > cap:
                p.resetBaseVelocity(other, (np.asarray(linear) * (cap / speed)).tolist(), angular,
                                    physicsClientId=self.client)

    # -- suction --------------------------------------------------------------------
    def body_under_cup(self, reach: float | None = None) -> tuple[int | None, np.ndarray | None]:
        """The body and point under the cup's centre, within the bellows' travel.

        The lip touches a tilted surface before the centre does; a bellows cup
        compresses until it conforms, so the centre may be up to radius * tan(max
        angle) (plus a little) away from the surface at first contact.
        """
        if reach is None:
            reach = self.cup.radius * float(np.tan(self.cup.max_normal_angle)) + 0.003
        a = self.axis()
        start = self.position - 0.002 * a
        hit = p.rayTest(start.tolist(), (start + (reach + 0.002) * a).tolist(), physicsClientId=self.client)[0]
        if hit[0] < 0 or hit[0] in (self.body, self.rod):
            return None, None
        self._link_under_cup = hit[1]
        return hit[0], np.asarray(hit[3])

    def activate_suction(self, masses: dict[int, float], porous: dict[int, bool],
                         tags: dict[int, SealTag] | None = None) -> SealResult:
        """Switch the vacuum on; seal and attach if the surface under the cup allows it
        (`tags`: where porous bodies still seal, `World.seal_tags`)."""
        self.suction_on = True
        if self.held is not None:
            return self.last_seal
        body, point = self.body_under_cup()
        if body is None or body not in masses:
            self.last_seal = SealResult(False, self.cup.open_vacuum_kpa, "no-contact")
            return self.last_seal
        # probe the surface as if the tool were not there, so its own shapes block no ray
        here_p, here_q = self.position, self.orientation
        self._place(np.array([0.0, 0.0, 50.0]), here_q)
        try:
            seal = evaluate_seal(self.client, body, point, self.axis(), masses[body], porous[body], self.cup,
                                 (tags or {}).get(body))
        finally:
            self._place(here_p, here_q)
        self.last_seal = seal
        self._sealed_at = self.position.copy()
        if seal.sealed:
            hinged = p.getNumJoints(body, physicsClientId=self.client) > 0
            self._held_link = self._link_under_cup if hinged else -1
            inv_p, inv_q = p.invertTransform(self.position.tolist(), self.orientation.tolist())
            obj_p, obj_q = link_pose(self.client, body, self._held_link)
            self._held_offset = p.multiplyTransforms(inv_p, inv_q, obj_p, obj_q)
            self.held = body
            self.last_held = body
            if hinged:
                self._held_constraint = p.createConstraint(
                    body, self._held_link, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], obj_p,
                    childFrameOrientation=obj_q, physicsClientId=self.client)
                p.changeConstraint(self._held_constraint, obj_p, obj_q, maxForce=self._held_pull(),
                                   physicsClientId=self.client)
                p.changeDynamics(body, -1, activationState=p.ACTIVATION_STATE_WAKE_UP, physicsClientId=self.client)
            for link_body in (self.body, self.rod):
                for link in links(self.client, body):
                    p.setCollisionFilterPair(link_body, body, -1, link, 0, physicsClientId=self.client)
        return seal

    def _pulled_off(self, step: float) -> bool:
        """The held piece of a hinged item is more than `PULLED_OFF_M` from where the cup
        holds it, beyond the `TRAIL_STEPS` steps of `step` metres that pybullet's constraint
        trails a moving target by: what hangs on it, or what it is caught under, pulls
        harder than the seal."""
        where = np.asarray(link_pose(self.client, self.held, self._held_link)[0])
        target = np.asarray(p.multiplyTransforms(self.position.tolist(), self.orientation.tolist(),
                                                 *self._held_offset)[0])
        return float(np.linalg.norm(where - target)) > PULLED_OFF_M + TRAIL_STEPS * step

    def _held_pull(self) -> float:
        """The most the seal pulls with, newtons: its vacuum over the cup's area."""
        return self.last_seal.vacuum_kpa * 1000.0 * self.cup.area

    def vacuum_kpa(self) -> float:
        """The physical vacuum under the cup now: the seal's while it holds an object or
        still presses on the surface it was switched on against; the open cup's leak once
        it has left that surface (an object that peeled off on the way up); 0 when off."""
        if not self.suction_on:
            return 0.0
        if self.held is not None:
            return self.last_seal.vacuum_kpa
        at = self._sealed_at
        if at is not None and float(np.linalg.norm(self.position - at)) <= PRESSED_TOLERANCE:
            return self.last_seal.vacuum_kpa
        return self.cup.open_vacuum_kpa

    def release(self) -> int | None:
        """Vacuum off: the held object (if any) is free again and falls under physics."""
        self.suction_on = False
        body = self._let_go()
        self.last_seal = SealResult(False, 0.0, "off")
        self._sealed_at = None
        return body

    def _let_go(self) -> int | None:
        """The held object is free again (the vacuum as it is: on, the open cup leaks)."""
        body = self.held
        if body is not None:
            for link_body in (self.body, self.rod):
                for link in links(self.client, body):
                    p.setCollisionFilterPair(link_body, body, -1, link, 1, physicsClientId=self.client)
        if self._held_constraint is not None:
            p.removeConstraint(self._held_constraint, physicsClientId=self.client)
            self._held_constraint = None
        self.held = None
        return body
