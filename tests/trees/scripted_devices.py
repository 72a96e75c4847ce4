"""Scripted HAL devices: they do what the test says and record what they were told
(used by conftest's `scripted` cell and by tests that subclass them)."""
from __future__ import annotations

import numpy as np

from hal.interfaces import Arm, ParallelGripper, Scale, SuctionCup
from hal.safety import SafetyEnvelope, WorkspaceBox
from hal.types import GripperReading, GuardedMoveResult, Pose, ScaleReading, SuctionReading


class ScriptedArm(Arm):
    """Moves instantly; a guarded move hits wherever `surface_z(x, y)` says."""

    def __init__(self, surface_z=lambda x, y: 0.03):
        super().__init__("arm", SafetyEnvelope((WorkspaceBox("cell", (-1, -1, -0.01), (1, 1, 1)),), 1.0))
        self.at = Pose((0.6, 0.0, 0.55), (1.0, 0.0, 0.0, 0.0))
        self.surface_z = surface_z
        self.log: list[tuple[str, tuple]] = []
        self.move_speeds: list[float | None] = []  # of each move_to in `log`, None: the arm's speed

    def _pose(self):
        return self.at

    def _joints(self):
        return tuple(self.at.position)

    def _move_to(self, target, speed):
        self.log.append(("move_to", target.position))
        self.move_speeds.append(speed)
        self.at = target
        return target

    def _guarded_move(self, target, speed):
        self.log.append(("guarded_move", target.position))
        x, y, z = target.position
        surface = self.surface_z(x, y)
        if surface is not None and z <= surface:
            self.at = Pose((x, y, surface), target.orientation)
            return GuardedMoveResult(True, self.at, 0.1)
        self.at = target
        return GuardedMoveResult(False, target, 0.1)

    def _home_pose(self):
        return Pose((0.6, 0.0, 0.55), (1.0, 0.0, 0.0, 0.0))


class ScriptedSuction(SuctionCup):
    """Seals when the arm is within `radius` of one of `good_spots`; `drop_on_lift` loses it later."""

    def __init__(self, arm: ScriptedArm, good_spots=(), radius=0.005):
        super().__init__("suction")
        self.arm, self.good, self.radius = arm, [np.asarray(s, float) for s in good_spots], radius
        self.sealed = False
        self.is_on = False
        self.drop_on_lift = False
        self.calls: list[str] = []

    def _set(self, on):
        self.calls.append("on" if on else "off")
        self.is_on = on
        here = np.asarray(self.arm.at.position)[:2]
        self.sealed = on and any(np.linalg.norm(here - s[:2]) < self.radius for s in self.good)
        return self._reading()

    def _release(self):
        return self._set(False)

    def _reading(self):
        if self.drop_on_lift and self.arm.at.position[2] > 0.2:
            self.sealed = False
        return SuctionReading(50.0 if self.sealed else 2.0, self.sealed, self.is_on, 0.0)


class FixedScale(Scale):
    """A scale that reads whatever the test sets `grams` to."""

    def __init__(self, grams):
        super().__init__("tote_scale")
        self.grams = grams

    def _reading(self):
        return ScaleReading(self.grams, True, 0.0)

    def _tare(self):
        pass

    def _zero(self):
        pass


class Jaws(ParallelGripper):
    """Jaws that close on a 4 cm object every time; `opened` records each opening asked for."""

    def __init__(self, stroke: float = 0.085):
        super().__init__("jaws")
        self.full, self.opened = stroke, []

    def _full_opening(self):
        return self.full

    def _open(self, width):
        self.opened.append(width)
        return GripperReading(self.full if width is None else width, False, 0.0)

    def _close_jaws(self, force):
        return GripperReading(0.04, True, 0.0)

    def _reading(self):
        return GripperReading(0.04, True, 0.0)


class ToolArm(ScriptedArm):
    """A scripted arm that carries a suction cup and jaws (declare them with `declare_tools`)."""

    def _tools(self):
        return ("cup", "fingers")
