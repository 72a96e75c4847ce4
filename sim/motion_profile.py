"""How far along its straight line a simulated tool is after each physics step.

A motion covers `dist` metres (and turns `rot` radians) at up to `speed`. Without an
acceleration limit the sim keeps its old profiles (the cup at constant speed, the jaws on
a smoothstep); with one (`[safety] max_acceleration`), a trapezoid: accelerate at the
limit, cruise, brake at the limit, so the sim arm honours the envelope's acceleration as
a real controller's trajectory generator would. Either way the turn is spread over at
least `rot / (2 dt)` steps (the sim's turn-rate cap).
"""
from __future__ import annotations

import math

import numpy as np


def uniform(n: int) -> np.ndarray:
    return np.arange(1, n + 1) / n


def smoothstep(n: int) -> np.ndarray:
    u = uniform(n)
    return u * u * (3.0 - 2.0 * u)


def trapezoid(dist: float, speed: float, accel: float, dt: float) -> np.ndarray:
    """Fractions of `dist` after each step of `dt` s under a trapezoidal speed profile."""
    if dist <= 0.0:
        return np.ones(1)
    ramp = speed / accel  # seconds to full speed
    if accel * ramp * ramp >= dist:  # never reaches full speed: a triangle
        ramp = math.sqrt(dist / accel)
        speed = accel * ramp
        total = 2.0 * ramp
    else:
        total = 2.0 * ramp + (dist - accel * ramp * ramp) / speed
    n = max(1, int(math.ceil(total / dt)))
    t = np.minimum(np.arange(1, n + 1) * dt, total)
    s = np.where(t < ramp, 0.5 * accel * t * t,
                 np.where(t <= total - ramp, 0.5 * accel * ramp * ramp + speed * (t - ramp),
                          dist - 0.5 * accel * (total - t) ** 2))
    s[-1] = dist
    return s / dist


def fractions(dist: float, rot: float, speed: float, dt: float, accel: float | None = None,
              smooth: bool = False, max_steps: int = 20000) -> np.ndarray:
    """The profile of one motion: fractions in (0, 1], the last 1."""
    min_steps = int(math.ceil(rot / (2.0 * dt)))
    if accel is not None:
        s = trapezoid(dist, speed, accel, dt)
        if len(s) < min_steps:  # turning sets the pace: stretch the same profile in time
            s = np.interp(uniform(min_steps), uniform(len(s)), s)
        return s[:max_steps] if len(s) <= max_steps else np.interp(uniform(max_steps), uniform(len(s)), s)
    step_len = max(speed * dt, 1e-6)
    if smooth:
        n = int(min(max(math.ceil(1.5 * dist / step_len), rot / (2.0 * dt), 1), max_steps))
        return smoothstep(n)
    n = min(int(math.ceil(max(dist / step_len, rot / (2.0 * dt), 1))), max_steps)
    return uniform(n)
