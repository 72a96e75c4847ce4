"""The sim arm honours an acceleration limit: trapezoidal profiles, checked on the tool's
own positions step by step."""
from __future__ import annotations

import numpy as np
import pytest

from sim.motion_profile import fractions, trapezoid

DT = 1.0 / 240.0


def speeds_and_accelerations(positions: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    v = np.diff(positions, axis=0) / dt
    return np.linalg.norm(v, axis=-1) if v.ndim > 1 else np.abs(v), np.abs(np.diff(v, axis=0) / dt)


@pytest.mark.parametrize("dist, speed, accel", [(0.5, 1.0, 2.0), (0.02, 1.0, 2.0), (0.3, 0.2, 5.0)])
def test_a_trapezoid_keeps_speed_and_acceleration_within_their_limits(dist, speed, accel):
    s = trapezoid(dist, speed, accel, DT)
    path = np.concatenate([[0.0], s * dist])
    v, a = speeds_and_accelerations(path, DT)
    assert s[-1] == 1.0 and np.all(np.diff(s) >= 0)
    assert v.max() <= speed + 1e-9
    # each step's speed change stays within the limit (the last step's rounding aside)
    assert np.abs(np.diff(np.concatenate([[0.0], v]))[:-1] / DT).max() <= accel * 1.0001
    # and it takes as long as the limit makes it: never faster than a triangle at the limit
    assert len(s) * DT >= 2 * np.sqrt(dist / accel) - DT


def test_without_a_limit_the_old_profiles_stay():
    assert np.allclose(fractions(0.25, 0.0, 1.0, DT), np.arange(1, 61) / 60)
    smooth = fractions(0.25, 0.0, 1.0, DT, smooth=True)
    assert len(smooth) == 90 and smooth[-1] == pytest.approx(1.0)


def test_the_sim_cup_accelerates_at_most_at_the_limit(cube_world):
    world = cube_world()
    effector = world.effector
    start = effector.position.copy()
    seen = [start.copy()]

    def record(routine):
        while True:
            try:
                next(routine)
            except StopIteration as done:
                return done.value
            seen.append(effector.position.copy())

    target = start + np.array([0.0, 0.3, 0.0])
    record(effector.move_steps(target, effector.orientation, 1.0, False, [], accel=2.0))
    positions = np.array(seen)
    assert np.allclose(positions[-1], target, atol=1e-6)
    v = np.linalg.norm(np.diff(positions, axis=0), axis=1) / DT
    dv = np.abs(np.diff(np.concatenate([[0.0], v]))) / DT
    assert dv[:-1].max() <= 2.0 * 1.001
    # without the limit the same move back starts at full speed in its first step
    seen[:] = [effector.position.copy()]
    record(effector.move_steps(start, effector.orientation, 1.0, False, []))
    first = np.linalg.norm(seen[1] - seen[0]) / DT
    assert first == pytest.approx(1.0, rel=0.05)
