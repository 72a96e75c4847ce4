"""Forward kinematics of a serial arm from its Denavit-Hartenberg table, for the safety
layer's check of joint motions (hal/safety.py).

A joint motion (MoveAbsJ) is linear in joint space, so its TCP path is a curve the
Cartesian check cannot see from the end points: the safety layer cuts it into small
pieces, puts each piece's ends through `tcp_pose`, and checks the straight pieces with a
margin that covers how far the curve can stray from them (`sweep`).

The deployment gives the table (standard DH: a, alpha, d, theta offset per joint), the
joint limits and where the robot's base stands in the cell frame; `ARM_MODELS` has an
example (`irb1600-1.45`, from ABB's product specification; check it against your
arm's). The tool's TCP in the flange frame comes from the active tool.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hal.safety import Body, Kinematics
from hal.types import Pose


@dataclass(frozen=True)
class ArmModel:
    """A DH table (a m, alpha deg, d m, theta offset deg per joint), joint limits (deg), and
    `flange`: the fixed turn (quaternion x, y, z, w) from the table's last frame to the
    controller's flange frame (ABB's tool0), which the tools' TCPs are given in."""

    dh: tuple[tuple[float, float, float, float], ...]
    limits_deg: tuple[tuple[float, float], ...]
    flange: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)


ARM_MODELS: dict[str, ArmModel] = {
    # IRB 1600-6/1.45: axis ranges from the product specification (axis 6 limited to +-400 there).
    # tool0 at the zero position, as ABB defines it: z out of the flange, forward (+x of the
    # base), x pointing down: the table's last frame turned half a turn about its z.
    "irb1600-1.45": ArmModel(
        dh=((0.150, -90.0, 0.4865, 0.0), (0.700, 0.0, 0.0, -90.0), (0.0, -90.0, 0.0, 0.0),
            (0.0, 90.0, 0.600, 0.0), (0.0, -90.0, 0.0, 0.0), (0.0, 0.0, 0.065, 0.0)),
        limits_deg=((-180.0, 180.0), (-90.0, 150.0), (-245.0, 65.0), (-200.0, 200.0), (-115.0, 115.0),
                    (-400.0, 400.0)),
        flange=(0.0, 0.0, 1.0, 0.0),
    ),
}


def _dh(a: float, alpha: float, d: float, theta: float) -> np.ndarray:
    ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
    return np.array([[ct, -st * ca, st * sa, a * ct],
                     [st, ct * ca, -ct * sa, a * st],
                     [0.0, sa, ca, d],
                     [0.0, 0.0, 0.0, 1.0]])


def pose_matrix(pose: Pose) -> np.ndarray:
    from hal.safety import rotation

    m = np.eye(4)
    m[:3, :3] = rotation(pose.orientation)
    m[:3, 3] = pose.xyz
    return m


def matrix_pose(m: np.ndarray) -> Pose:
    """The Pose of a 4x4 rigid transform (quaternion x, y, z, w)."""
    r = m[:3, :3]
    w = math.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2.0, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2.0, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2.0, r[1, 0] - r[0, 1])
    return Pose.from_arrays(m[:3, 3], (x, y, z, w))


class SerialArm(Kinematics):
    """A serial arm's TCP in the cell frame: base transform x DH chain x tool frame."""

    def __init__(self, model: ArmModel, base: Pose = Pose((0.0, 0.0, 0.0)), tcp: Pose = Pose((0.0, 0.0, 0.0))) -> None:
        if len(model.dh) != len(model.limits_deg):
            raise ValueError(f"{len(model.dh)} DH rows but {len(model.limits_deg)} joint limits")
        self.model = model
        self.dof = len(model.dh)
        self.limits = tuple((math.radians(lo), math.radians(hi)) for lo, hi in model.limits_deg)
        self.base = pose_matrix(base)
        self.tcp = pose_matrix(Pose((0.0, 0.0, 0.0), model.flange)) @ pose_matrix(tcp)
        # no part of the arm's chain is farther from any joint axis than this
        self.reach = sum(abs(a) + abs(d) for a, _, d, _ in model.dh) + float(np.linalg.norm(self.tcp[:3, 3]))

    def with_tcp(self, tcp: Pose) -> "SerialArm":
        out = SerialArm(self.model, Pose((0.0, 0.0, 0.0)), tcp)
        out.base = self.base
        return out

    def tcp_pose(self, q: np.ndarray) -> Pose:
        m = self.base.copy()
        for value, (a, alpha, d, offset) in zip(q, self.model.dh):
            m = m @ _dh(a, math.radians(alpha), d, float(value) + math.radians(offset))
        return matrix_pose(m @ self.tcp)

    def sweep(self, dq: np.ndarray, body: Body) -> float:
        """How far any point of the TCP's body can move while the joints move by `dq`: a
        joint turning by x moves a point r from its axis by at most r x."""
        return (self.reach + body.reach()) * float(np.sum(np.abs(dq)))


def arm_model(name: str | None = None, dh: Sequence[Sequence[float]] | None = None,
              limits_deg: Sequence[Sequence[float]] | None = None) -> ArmModel:
    """A named model of `ARM_MODELS`, or one from a DH table and limits (a deployment's own)."""
    if dh is not None:
        if limits_deg is None:
            raise ValueError("a DH table needs its joint limits (joint_limits_deg)")
        return ArmModel(tuple(tuple(float(v) for v in row) for row in dh),  # type: ignore[misc]
                        tuple(tuple(float(v) for v in row) for row in limits_deg))  # type: ignore[misc]
    if name not in ARM_MODELS:
        raise ValueError(f"unknown arm model {name!r}; known: {sorted(ARM_MODELS)} (or give dh and joint_limits_deg)")
    return ARM_MODELS[name]
