"""Flat deformable items as a few rigid pieces on hinges.

A scan of a folded table cloth is one rigid slab to pybullet: lifted by the cup it
carried what lay on it like a tray, and on a pile that stands over the tote's walls what
slid off the tray went over them (the table cloth and the face cloth carried 11 of the 27
objects that riders took out of the cell in the fault-mix runs of 2026-12-24). A real
table cloth or towel sags where nothing holds it and sheds what lies on it near where it
lay. So a flat deformable item (`hinge_plan`: type "deformable", its thinnest side at
most `FLAT_RATIO` of its longest) is cut across its longest side into 2 or 3 pieces of
about `PIECE_LENGTH`, each a link of its own, joined to the middle piece by a hinge
(+-`HINGE_LIMIT`) whose friction (`set_hinge_friction`) holds a piece against
`HINGE_STIFFNESS` of its own weight's torque: it lies as it fell and sags when lifted.

The base link is the middle piece (the first of two), so a body's base position, which
the sim takes as the object's position, stays within the item. Every piece keeps the
item's texture (one atlas); the pieces' masses are shares of the item's weight by length.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.pb import p

#: Thinnest side over longest side at most this: flat enough to fold (the table cloth
#: 0.06, the face cloth 0.21, the gloves and the balloons 0.15-0.21; the bath sponge,
#: the Epsom salts and the marbles, bags of some bulk, stay one piece).
FLAT_RATIO = 0.25
#: About how long a piece is, metres (the table cloth's 40 cm in three, the others in two).
PIECE_LENGTH = 0.13
#: How far a piece may fold either way from flat, radians.
HINGE_LIMIT = np.deg2rad(100.0)
#: The hinge's friction as a share of the torque the piece's own weight puts on it held
#: flat: below 1, so it sags under its own weight, and far more under anything on it.
HINGE_STIFFNESS = 0.3
GRAVITY = 9.81


@dataclass(frozen=True)
class HingePlan:
    """Where an item is cut: along `axis` (its longest side) at `cuts` (mesh frame, from the
    low end to the high end), hinged about `hinge_axis`."""

    axis: int
    hinge_axis: int
    cuts: tuple[float, ...]  # n + 1 boundaries of the n pieces along `axis`

    @property
    def pieces(self) -> int:
        return len(self.cuts) - 1

    @property
    def base(self) -> int:
        """The piece that is the base link: the middle one (of two, the first)."""
        return (self.pieces - 1) // 2

    def centre(self, k: int) -> float:
        return (self.cuts[k] + self.cuts[k + 1]) / 2

    def hinge(self, k: int) -> float:
        """Where piece k (not the base) hangs on the base, along `axis`."""
        return self.cuts[self.base] if k < self.base else self.cuts[self.base + 1]


def hinge_plan(extent: tuple[float, float, float], item_type: str) -> HingePlan | None:
    """How to cut an item whose mesh is centred on its box of `extent` (its size along the
    mesh's x, y, z), or None for one rigid piece."""
    dims = np.asarray(extent, dtype=float)
    if item_type != "deformable" or dims.min() > FLAT_RATIO * dims.max():
        return None
    axis, thin = int(np.argmax(dims)), int(np.argmin(dims))
    hinge_axis = 3 - axis - thin
    n = int(np.clip(round(dims[axis] / PIECE_LENGTH), 2, 3))
    half = dims[axis] / 2
    return HingePlan(axis, hinge_axis, tuple(float(c) for c in np.linspace(-half, half, n + 1)))


def link_origin(plan: HingePlan, k: int) -> np.ndarray:
    """Piece k's link frame in the mesh frame: the base piece's centre, else its hinge."""
    o = np.zeros(3)
    o[plan.axis] = plan.centre(k) if k == plan.base else plan.hinge(k)
    return o


def urdf_text(name: str, mass: float, plan: HingePlan, visuals: list[str], collisions: list[str]) -> str:
    """A URDF of the pieces: the base piece, and each other piece on a revolute joint at its
    hinge. Each piece's mesh files are in its own link frame (`link_origin`)."""
    m = plan.base
    share = mass / plan.pieces  # equal lengths
    axis = [0, 0, 0]
    axis[plan.hinge_axis] = 1

    def vec(v) -> str:
        return " ".join(f"{x:.5f}" for x in v)

    def link(k: int) -> str:
        com = np.zeros(3)
        com[plan.axis] = plan.centre(k)
        com = com - link_origin(plan, k)
        return (f'  <link name="piece{k}">\n'
                f'    <inertial><origin xyz="{vec(com)}"/><mass value="{share:.4f}"/>'
                f'<inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>\n'
                f'    <visual><geometry><mesh filename="{visuals[k]}"/></geometry></visual>\n'
                f'    <collision><geometry><mesh filename="{collisions[k]}"/></geometry></collision>\n'
                f'  </link>\n')

    parts = [f'<?xml version="1.0"?>\n<robot name="{name}">\n', link(m)]
    for k in range(plan.pieces):
        if k == m:
            continue
        parts.append(link(k))
        parts.append(f'  <joint name="hinge{k}" type="revolute">\n'
                     f'    <parent link="piece{m}"/><child link="piece{k}"/>\n'
                     f'    <origin xyz="{vec(link_origin(plan, k) - link_origin(plan, m))}"/>'
                     f'<axis xyz="{vec(axis)}"/>\n'
                     f'    <limit lower="{-HINGE_LIMIT:.4f}" upper="{HINGE_LIMIT:.4f}" effort="10" velocity="20"/>\n'
                     f'  </joint>\n')
    parts.append("</robot>\n")
    return "".join(parts)


# -- bodies in a world --------------------------------------------------------------
def links(client: int, body: int) -> list[int]:
    """The body's link indices, the base (-1) first."""
    return [-1] + list(range(p.getNumJoints(body, physicsClientId=client)))


def body_aabb(client: int, body: int) -> tuple[np.ndarray, np.ndarray]:
    """The box around every link of the body."""
    boxes = [p.getAABB(body, link, physicsClientId=client) for link in links(client, body)]
    return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)


def set_hinge_friction(client: int, body: int, stiffness: float = HINGE_STIFFNESS) -> None:
    """Each hinge resists with `stiffness` times the torque its piece's weight puts on it
    when held flat (pybullet's default joint motor, as a bounded-force brake)."""
    for j in range(p.getNumJoints(body, physicsClientId=client)):
        info = p.getDynamicsInfo(body, j, physicsClientId=client)
        mass, lever = info[0], float(np.linalg.norm(info[3]))  # the piece's COM from its hinge
        p.setJointMotorControl2(body, j, p.VELOCITY_CONTROL, targetVelocity=0.0,
                                force=stiffness * mass * GRAVITY * lever, physicsClientId=client)


def body_com(client: int, body: int) -> np.ndarray:
    """The body's centre of mass, world frame (all its links)."""
    parts = links(client, body)
    if len(parts) == 1:
        return np.asarray(p.getBasePositionAndOrientation(body, physicsClientId=client)[0])
    masses = np.array([p.getDynamicsInfo(body, link, physicsClientId=client)[0] for link in parts])
    centres = np.array([link_pose(client, body, link)[0] for link in parts])
    return masses @ centres / masses.sum()


def still(client: int, body: int) -> None:
    """Stop every piece of the body: what the cup's constraint drove into a pile pulls off
    with the constraint's momentum (a 45 g piece under the seal's 27 N gains 2.5 m/s in
    one step), not as a cloth slipping off a cup would."""
    p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=client)
    for j in range(p.getNumJoints(body, physicsClientId=client)):
        p.resetJointState(body, j, p.getJointState(body, j, physicsClientId=client)[0], 0.0, physicsClientId=client)


def link_pose(client: int, body: int, link: int) -> tuple[tuple, tuple]:
    """World position and orientation of a link's centre of mass (the base's for -1)."""
    if link < 0:
        return p.getBasePositionAndOrientation(body, physicsClientId=client)
    state = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=client)
    return state[0], state[1]
