"""What the simulated sensors add to physics: noise, as the real devices have it.

Each function takes the physical quantity and a seeded generator and returns what the
device reports; none of them sees why the quantity is what it is (docs/sensor-models.md).
"""
from __future__ import annotations

import numpy as np

#: Standard deviation of the vacuum sensor, kPa (an EPick reads whole kPa; its pump ripples).
VACUUM_NOISE_KPA = 0.4


def suction_sensor(vacuum_kpa: float, rng: np.random.Generator, noise_kpa: float = VACUUM_NOISE_KPA) -> float:
    """The vacuum sensor's reading: the physical vacuum plus Gaussian noise, never below 0."""
    return max(0.0, float(vacuum_kpa + rng.normal(0.0, noise_kpa)))


class ScaleSensor:
    """A load cell under a bin: noise, a ringing settle after every change, a slow drift,
    and no stable reading while something (the arm) presses on what it weighs.

    `read(true_grams, t, touched, still)` -> (grams, stable). After the true load changes
    by more than `change_grams`, the reading overshoots by `overshoot` of the change and
    rings down (`ring_hz`, time constant `ring_tau_s`), and reports unstable for
    `settle_s`. While `touched`, the reading carries the press (`touch_grams` of noise)
    and is unstable; while the load still moves (`still` False), unstable too. The zero
    drifts at a rate drawn per scale (`drift_grams_per_s` standard deviation).
    """

    def __init__(self, rng: np.random.Generator, noise_grams: float = 1.0, settle_s: float = 1.2,
                 ring_tau_s: float = 0.35, ring_hz: float = 3.0, overshoot: float = 0.25,
                 touch_grams: float = 25.0, drift_grams_per_s: float = 0.01, change_grams: float = 0.3) -> None:
        self.rng = rng
        self.noise_grams = float(noise_grams)
        self.settle_s = float(settle_s)
        self.ring_tau_s, self.ring_hz, self.overshoot = float(ring_tau_s), float(ring_hz), float(overshoot)
        self.touch_grams = float(touch_grams)
        self.change_grams = float(change_grams)
        self.drift_rate = float(rng.normal(0.0, drift_grams_per_s)) if drift_grams_per_s > 0 else 0.0
        self._load: float | None = None
        self._changed_at = -np.inf
        self._step = 0.0

    def read(self, true_grams: float, t: float, touched: bool = False, still: bool = True) -> tuple[float, bool]:
        if self._load is None:
            self._load = float(true_grams)
        elif abs(true_grams - self._load) > self.change_grams:
            self._step = float(true_grams - self._load)
            self._load = float(true_grams)
            self._changed_at = t
        since = t - self._changed_at
        ring = 0.0
        if np.isfinite(since):
            ring = self.overshoot * self._step * np.exp(-since / self.ring_tau_s) * np.cos(2 * np.pi * self.ring_hz * since)
        grams = true_grams + ring + self.drift_rate * t + float(self.rng.normal(0.0, self.noise_grams))
        if touched:
            grams += float(self.rng.normal(0.0, self.touch_grams))
        stable = since >= self.settle_s and not touched and still
        return grams, bool(stable)


#: SR300-like depth: noise growing with the square of the distance, a working range,
#: holes at depth edges, on dark surfaces (the IR pattern is absorbed) and on transparent
#: ones (it passes through), colour noise and a small gain change per frame.
DEPTH_SIGMA_M = (0.0007, 0.0025)  # sigma(z) = a + b z^2, metres
DEPTH_RANGE_M = (0.2, 1.5)
EDGE_STEP_M = 0.01  # a neighbour this much nearer or further: a depth edge
EDGE_DROP = 0.6  # share of edge pixels without depth
DARK_LUMA = 35  # 0..255: darker than this absorbs the pattern
DARK_DROP = 0.6
TRANSPARENT_DROP = 0.9
COLOR_SIGMA = 2.0  # per channel, 0..255
GAIN_SIGMA = 0.02


def rgbd_sensor(color: np.ndarray, depth: np.ndarray, transparent: np.ndarray | None,
                rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A rendered frame as an SR300 would report it (deterministic for a seeded `rng`).

    `transparent`: pixels showing a transparent surface (None: none)."""
    z = depth.astype(np.float32)
    valid = z > 0
    sigma = DEPTH_SIGMA_M[0] + DEPTH_SIGMA_M[1] * z * z
    noisy = z + rng.standard_normal(z.shape).astype(np.float32) * sigma
    drop = ~valid | (z < DEPTH_RANGE_M[0]) | (z > DEPTH_RANGE_M[1])
    padded = np.pad(z, 1, mode="edge")
    step = np.zeros_like(z)
    h, w = z.shape
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            step = np.maximum(step, np.abs(padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] - z))
    u = rng.random(z.shape)
    drop |= (step > EDGE_STEP_M) & (u < EDGE_DROP)
    luma = color.astype(np.float32) @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
    drop |= (luma < DARK_LUMA) & (rng.random(z.shape) < DARK_DROP)
    if transparent is not None:
        drop |= transparent & (rng.random(z.shape) < TRANSPARENT_DROP)
    out_depth = np.where(drop, 0.0, noisy).astype(np.float32)
    gain = 1.0 + rng.normal(0.0, GAIN_SIGMA)
    out_color = color.astype(np.float32) * gain + rng.standard_normal(color.shape).astype(np.float32) * COLOR_SIGMA
    return np.clip(out_color, 0, 255).astype(np.uint8), out_depth
