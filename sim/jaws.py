"""A floating parallel-jaw gripper that grasps by physics (friction, finger gap).

Unlike the suction tool, which carries a sealed object rigidly, the jaws hold an object
only through contact forces: two prismatic fingers squeeze with a bounded force, and
the palm is moved by a fixed constraint of bounded force towards the commanded pose,
so a grasp that slips, or an object too heavy for the friction, falls out as it would.

Geometry (tool frame, +z = approach direction, fingers slide along +-y):
the tool centre point is between the finger tips; each finger is `FINGER_SIZE`
(x length along the jaw, y thickness, z height) and opens to `max_width` between the
inner faces.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.motion_profile import fractions

from sim.effector import slerp
from sim.pb import p, run_to_end

FINGER_SIZE = (0.06, 0.012, 0.036)  # 6 cm along the jaw, 1.2 cm thick, 3.6 cm tall (the baseline plans for 3.6 cm of room beside an object)
PALM_SIZE = (0.06, 0.134, 0.02)  # no wider than the fingers fully open: a finger can slide along a wall
#: A stroke is over when the fingers have been still this many steps: a real gripper reports
#: its motion done when the fingers stop (at the commanded width, or on an object), not
#: after a fixed time; 58 strokes of the seed-7 demo stopped after 78 steps on average.
STILL_STEPS = 6
#: Stopped on an object, the fingers squeeze this many steps more before the stroke ends
#: (0.1 s: the contact settles before anything moves the jaws).
SQUEEZE_STEPS = 24
#: Speed, m/s, below which the finger gap (or the palm) counts as still.
STILL_SPEED = 1e-3
#: A palm this close to its commanded position, metres, has arrived.
CAUGHT_UP_M = 5e-4


@dataclass(frozen=True)
class JawReading:
    width: float  # metres between the inner finger faces
    object_detected: bool  # the fingers stopped before closing fully


class JawGripper:
    def __init__(self, client: int, time_step: float, max_width: float = 0.11, finger_force: float = 100.0,
                 palm_force: float = 800.0, friction: float = 1.0, pad_spin_friction: float = 0.01,
                 start: tuple[float, float, float] = (0.6, 0.3, 0.6)) -> None:
        self.client = client
        self.time_step = time_step
        self.max_width = max_width
        self.finger_force = finger_force
        self.palm_force = palm_force
        self.closed_below = 0.004  # metres: fingers closer than this hold nothing
        fx, fy, fz = FINGER_SIZE
        px, py, pz = PALM_SIZE
        palm_col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[px / 2, py / 2, pz / 2],
                                          collisionFramePosition=[0, 0, -fz - pz / 2], physicsClientId=client)
        palm_vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[px / 2, py / 2, pz / 2],
                                       visualFramePosition=[0, 0, -fz - pz / 2], rgbaColor=[0.25, 0.25, 0.3, 1],
                                       physicsClientId=client)
        f_col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[fx / 2, fy / 2, fz / 2], physicsClientId=client)
        f_vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[fx / 2, fy / 2, fz / 2], rgbaColor=[0.6, 0.6, 0.65, 1],
                                    physicsClientId=client)
        down = p.getQuaternionFromEuler([np.pi, 0, 0])
        # finger joints slide along the tool y axis; joint value = that finger's offset from the centre line
        self.body = p.createMultiBody(
            baseMass=1.0, baseCollisionShapeIndex=palm_col, baseVisualShapeIndex=palm_vis,
            basePosition=start, baseOrientation=down,
            linkMasses=[0.1, 0.1], linkCollisionShapeIndices=[f_col, f_col], linkVisualShapeIndices=[f_vis, f_vis],
            linkPositions=[[0, 0, -fz / 2], [0, 0, -fz / 2]], linkOrientations=[[0, 0, 0, 1], [0, 0, 0, 1]],
            linkInertialFramePositions=[[0, 0, 0], [0, 0, 0]], linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2,
            linkParentIndices=[0, 0], linkJointTypes=[p.JOINT_PRISMATIC, p.JOINT_PRISMATIC],
            linkJointAxis=[[0, 1, 0], [0, -1, 0]], physicsClientId=client,
        )
        for link in (-1, 0, 1):
            p.changeDynamics(self.body, link, lateralFriction=friction, physicsClientId=client)
        for link in (0, 1):  # pads, not points: a pinched object resists pivoting about the squeeze axis
            p.changeDynamics(self.body, link, spinningFriction=pad_spin_friction, physicsClientId=client)
        for j in (0, 1):
            p.changeDynamics(self.body, j, jointLowerLimit=0.0, jointUpperLimit=max_width / 2 + fy / 2,
                             physicsClientId=client)
        self.constraint = p.createConstraint(self.body, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], start,
                                             childFrameOrientation=down, physicsClientId=client)
        self.position = np.asarray(start, dtype=float)
        self.orientation = np.asarray(down, dtype=float)
        self.closing = False  # the fingers are commanded shut (they hold whatever stopped them)
        self._command_fingers(max_width)
        self.steps = 0
        self._settle(240)

    # -- fingers --------------------------------------------------------------------
    def _command_fingers(self, width: float) -> None:
        offset = np.clip(width, 0.0, self.max_width) / 2 + FINGER_SIZE[1] / 2
        for j in (0, 1):
            p.setJointMotorControl2(self.body, j, p.POSITION_CONTROL, targetPosition=float(offset),
                                    force=self.finger_force, maxVelocity=0.2, physicsClientId=self.client)

    def width(self) -> float:
        """Distance between the inner finger faces, metres."""
        offsets = [p.getJointState(self.body, j, physicsClientId=self.client)[0] for j in (0, 1)]
        return float(sum(offsets) - FINGER_SIZE[1])

    def open(self, width: float | None = None, steps: int = 240) -> JawReading:
        """Open to `width` (fully: None); the stroke ends when the fingers stop, after at most `steps`."""
        return run_to_end(self.open_steps(width, steps))

    def close(self, steps: int = 240) -> JawReading:
        """Close with the finger force until the fingers stop (at most `steps`); detected when
        they stop on something, which they then squeeze `SQUEEZE_STEPS` more."""
        return run_to_end(self.close_steps(steps))

    def open_steps(self, width: float | None = None, steps: int = 240):
        """`open` as a step routine (yields after each physics step)."""
        self.closing = False
        self._command_fingers(self.max_width if width is None else width)
        yield from self.stroke_steps(steps)
        return (yield from self.reading_steps())

    def close_steps(self, steps: int = 240):
        """`close` as a step routine. Stopped early, the fingers keep their force on
        whatever they have reached (what is between them stays held)."""
        self.closing = True
        self._command_fingers(0.0)
        yield from self.stroke_steps(steps)
        if self.width() > self.closed_below:
            yield from self.settle_steps(SQUEEZE_STEPS)
        return (yield from self.reading_steps())

    def stroke_steps(self, max_steps: int):
        """Step until the fingers have been still for `STILL_STEPS` steps, at most `max_steps`."""
        still = 0
        for _ in range(max_steps):
            yield from self.settle_steps(1)
            still = still + 1 if self._fingers_still() else 0
            if still >= STILL_STEPS:
                return

    def _fingers_still(self) -> bool:
        """The gap between the fingers has stopped changing. The two fingers are driven
        apart, not coupled as a real gripper's are: squeezing an object they may slide
        together across the palm, a drift the gripper's gap reading does not see."""
        v0, v1 = (p.getJointState(self.body, j, physicsClientId=self.client)[1] for j in (0, 1))
        return abs(v0 + v1) < STILL_SPEED

    def reading(self, max_steps: int = 240) -> JawReading:
        """The finger gap once the fingers have stopped, as a real gripper reports object
        detection only when its fingers stop short of closed (an object that slipped out a
        moment ago leaves them still moving, not holding)."""
        return run_to_end(self.reading_steps(max_steps))

    def reading_steps(self, max_steps: int = 240):
        """`reading` as a step routine: it waits (up to `max_steps`) for the fingers to stop."""
        for _ in range(max_steps):
            if self._fingers_still():
                break
            yield from self.settle_steps(1)
        w = self.width()
        return JawReading(w, w > self.closed_below)

    def between_fingers(self) -> list[int]:
        """Bodies touching both fingers: what the jaws hold."""
        a = {c[2] for c in p.getContactPoints(bodyA=self.body, linkIndexA=0, physicsClientId=self.client)}
        b = {c[2] for c in p.getContactPoints(bodyA=self.body, linkIndexA=1, physicsClientId=self.client)}
        return sorted((a & b) - {self.body})

    # -- palm motion ----------------------------------------------------------------
    def _settle(self, steps: int) -> None:
        for _ in range(steps):
            p.stepSimulation(physicsClientId=self.client)
        self.steps += steps

    def settle_steps(self, steps: int):
        for _ in range(steps):
            p.stepSimulation(physicsClientId=self.client)
            self.steps += 1
            yield self.time_step

    def move(self, position, orientation, speed: float, guarded: bool, max_steps: int = 20000,
             carried: frozenset[int] = frozenset()) -> tuple[bool, float]:
        return run_to_end(self.move_steps(position, orientation, speed, guarded, max_steps, carried))

    def move_steps(self, position, orientation, speed: float, guarded: bool, max_steps: int = 20000,
                   carried: frozenset[int] = frozenset(), accel: float | None = None):
        """Drive the palm along a straight line at `speed`; `guarded` stops at the first contact
        of the palm, the fingers or a `carried` body with anything else, backing off to the
        last free increment (as the suction tool does). Contacts between the fingers and what
        they carry are the grasp, not a collision. Returns (hit, distance travelled)."""
        start, start_q = self.position.copy(), self.orientation.copy()
        goal = np.asarray(position, dtype=float)
        goal_q = np.asarray(orientation, dtype=float)
        goal_q = goal_q / np.linalg.norm(goal_q)
        dist = float(np.linalg.norm(goal - start))
        rot = 2 * np.arccos(min(1.0, abs(float(np.dot(start_q, goal_q)))))
        # a smooth start and stop (smoothstep: the peak speed is 1.5 x the mean), as an arm's
        # trajectory generator would: a jump to full speed would shake a held object loose
        prev = start
        for s in fractions(dist, rot, speed, self.time_step, accel, smooth=True, max_steps=max_steps):
            target = start + (goal - start) * s
            q = slerp(start_q, goal_q, s)
            p.changeConstraint(self.constraint, target.tolist(), q.tolist(), maxForce=self.palm_force,
                               physicsClientId=self.client)
            p.stepSimulation(physicsClientId=self.client)
            self.steps += 1
            self.position, self.orientation = target, q
            yield self.time_step  # closed here (stopped), the palm holds where this step put it
            if guarded and self._in_contact(carried):
                p.changeConstraint(self.constraint, prev.tolist(), q.tolist(), maxForce=self.palm_force,
                                   physicsClientId=self.client)
                self.position = prev
                yield from self.settle_steps(10)
                return True, float(np.linalg.norm(prev - start))
            prev = target
        self.orientation = goal_q
        yield from self.catch_up_steps(30)
        return False, dist

    def catch_up_steps(self, max_steps: int):
        """Let the palm catch up with its constraint: until it is within `CAUGHT_UP_M` of
        the commanded position and still (`STILL_SPEED`), at most `max_steps` steps."""
        for _ in range(max_steps):
            yield from self.settle_steps(1)
            where = np.asarray(p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)[0])
            speed = np.asarray(p.getBaseVelocity(self.body, physicsClientId=self.client)[0])
            if np.linalg.norm(where - self.position) < CAUGHT_UP_M and np.linalg.norm(speed) < STILL_SPEED:
                return

    def _in_contact(self, carried: frozenset[int]) -> bool:
        """Anything touching the jaws, or what they carry, that is not part of the grasp."""
        for c in p.getContactPoints(bodyA=self.body, physicsClientId=self.client):
            if c[2] not in carried:
                return True
        for body in carried:
            for c in p.getContactPoints(bodyA=body, physicsClientId=self.client):
                if c[2] != self.body and c[2] not in carried:
                    return True
        return False

    def teleport(self, position, orientation) -> None:
        """Put the jaws somewhere at once (a tool change, parking): no physics on the way."""
        pos, q = np.asarray(position, dtype=float), np.asarray(orientation, dtype=float)
        p.resetBasePositionAndOrientation(self.body, pos.tolist(), q.tolist(), physicsClientId=self.client)
        p.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)
        p.changeConstraint(self.constraint, pos.tolist(), q.tolist(), maxForce=self.palm_force,
                           physicsClientId=self.client)
        self.position, self.orientation = pos, q

    def actual_pose(self) -> tuple[np.ndarray, np.ndarray]:
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        return np.asarray(pos), np.asarray(orn)
