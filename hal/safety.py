"""The safety envelope: arm targets are checked here before anything is sent.

A deployment declares workspace boxes (the tool centre point must stay inside at least
one) and speed limits. `hal.interfaces.Arm` calls `check_move` in every backend's move,
so a new backend cannot forget it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hal.errors import SafetyViolation
from hal.types import Pose


@dataclass(frozen=True)
class WorkspaceBox:
    name: str
    min: tuple[float, float, float]
    max: tuple[float, float, float]

    def contains(self, point: np.ndarray, margin: float = 1e-9) -> bool:
        p = np.asarray(point, dtype=float)
        return bool(np.all(p >= np.asarray(self.min) - margin) and np.all(p <= np.asarray(self.max) + margin))


@dataclass(frozen=True)
class SafetyEnvelope:
    workspaces: tuple[WorkspaceBox, ...] = field(default_factory=tuple)
    max_speed: float = 0.5  # m/s, tool centre point
    max_acceleration: float | None = None  # m/s^2, informative for backends that take it

    def check_move(self, device: str, operation: str, target: Pose, speed: float) -> None:
        """Raise SafetyViolation unless `target` and `speed` are inside the envelope."""
        if not np.all(np.isfinite(target.xyz)) or not np.all(np.isfinite(target.orientation)):
            raise SafetyViolation(device, operation, f"target {target.position} is not finite")
        self.check_speed(device, operation, speed)
        if self.workspaces and not any(box.contains(target.xyz) for box in self.workspaces):
            names = ", ".join(box.name for box in self.workspaces)
            x, y, z = target.position
            raise SafetyViolation(
                device, operation, f"target ({x:.3f}, {y:.3f}, {z:.3f}) m is outside every workspace box ({names})"
            )

    def check_speed(self, device: str, operation: str, speed: float) -> None:
        if not (speed > 0.0) or not np.isfinite(speed):
            raise SafetyViolation(device, operation, f"speed {speed} m/s must be a positive number")
        if speed > self.max_speed + 1e-12:
            raise SafetyViolation(
                device, operation, f"speed {speed:.3f} m/s exceeds the limit {self.max_speed:.3f} m/s"
            )
