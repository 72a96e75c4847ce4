"""Adapters from the pybullet `SimWorld` to the device emulators' models.

Each emulator (sim/devices/*_emulator.py) reads or drives a small model object
(a Protocol in its module); these classes implement those models on a `SimWorld`, so
the real drivers, talking real bytes to the emulators, act on the pybullet cell.

SimWorld is not thread-safe and the emulators serve from their own threads: every
model here takes `world_lock(world)`, one re-entrant lock per world, which anything
else touching the same world from another thread (the sim arm, a test) should take too:

    with world_lock(world):
        world.effector.move(...)
"""
from __future__ import annotations

import threading

import numpy as np

from sim.devices.epick_emulator import SuctionState
from sim.sensors import suction_sensor
from sim.world import SimWorld


def world_lock(world: SimWorld) -> threading.RLock:
    """The one lock of `world` (`SimWorld.lock`), shared by all emulators, models and sim devices of it."""
    return world.lock


class SimScaleModel:
    """The scale under a bin: the masses resting in it (`SimWorld.bin_mass`), in grams.

    For `MTSICSEmulator` and `CANopenScaleEmulator`: `gross_grams() -> (grams, stable)`.
    """

    def __init__(self, world: SimWorld, location: str, noise_grams: float = 0.0, seed: int = 0,
                 fixture_grams: float = 0.0) -> None:
        world.layout.bin(location)  # KeyError for an unknown bin, now rather than in a thread
        self.world = world
        self.location = location
        self.noise_grams = float(noise_grams)
        self.fixture_grams = float(fixture_grams)  # what sits on the scale besides the contents (the bin)
        self._rng = np.random.default_rng([seed, sum(map(ord, location))])

    def gross_grams(self) -> tuple[float, bool]:
        with world_lock(self.world):
            kg, still = self.world.bin_mass(self.location)
        noise = float(self._rng.normal(0.0, self.noise_grams)) if self.noise_grams > 0 else 0.0
        return self.fixture_grams + kg * 1000.0 + noise, still


class SimSuctionModel:
    """The effector's cup on the world: the seal model decides; for `EPickEmulator`."""

    def __init__(self, world: SimWorld, settle_steps: int = 60) -> None:
        self.world = world
        self.settle_steps = int(settle_steps)
        self._rng = np.random.default_rng([world.seed, 7])

    def grip(self) -> SuctionState:
        with world_lock(self.world):
            self.world.activate_suction()
            return self.state()

    def release(self) -> SuctionState:
        with world_lock(self.world):
            had = self.world.effector.held is not None
            self.world.effector.release()
            if had:
                self.world.step(self.settle_steps)  # the object settles where it was let go
            return self.state()

    def state(self) -> SuctionState:
        with world_lock(self.world):
            e = self.world.effector
            vacuum = suction_sensor(e.vacuum_kpa(), self._rng) if e.suction_on else 0.0
            return SuctionState(e.suction_on, vacuum)


class SimGripperModel:
    """Jaws for `RobotiqGripperEmulator`: the world's parallel jaws (sim/jaws.py), which the
    arm carries when its tool is "gripper". A target at (or near) zero closes them with
    force until they stop, on an object or fully; any other target opens or closes them
    to that width. Without a world (tests of the emulator alone): a simple state, with an
    optional object of `object_width` metres between the fingers."""

    CLOSE_BELOW = 0.002  # metres: a target this narrow is "close on whatever is there"

    def __init__(self, world: SimWorld | None = None, object_width: float | None = None) -> None:
        self.world = world
        self.object_width = object_width
        self.width = float("inf")

    def move(self, target_width: float, force: float) -> tuple[float, bool]:
        if self.world is None:
            start, self.width = self.width, float(target_width)
            if self.object_width is not None and target_width < self.object_width <= start + 1e-9:
                self.width = float(self.object_width)
                return self.width, True
            return self.width, False
        from sim.pb import run_to_end

        with world_lock(self.world):
            jaws = self.world.jaws
            if target_width <= self.CLOSE_BELOW:
                reading = run_to_end(jaws.close_steps())
                self.world.note_picked()
                return float(reading.width), bool(reading.object_detected)
            reading = run_to_end(jaws.open_steps(min(float(target_width), jaws.max_width)))
            return float(reading.width), False
