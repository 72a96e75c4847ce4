"""Real drivers, real bytes, through the emulators, acting on the pybullet cell."""
from __future__ import annotations

import time
import uuid

import numpy as np
import pytest

from hal.backends.canopen_scale import CANopenScale
from hal.backends.epick import EPickSuctionCup
from hal.backends.mtsics import MTSICSScale
from hal.backends.robotiq_gripper import RobotiqGripper
from sim.devices.canopen_scale_emulator import CANopenScaleEmulator
from sim.devices.epick_emulator import EPickEmulator
from sim.devices.mtsics_emulator import MTSICSEmulator
from sim.devices.robotiq_gripper_emulator import RobotiqGripperEmulator
from sim.devices.sim_models import SimGripperModel, SimScaleModel, SimSuctionModel, world_lock

DOWN_Q = np.array([1.0, 0.0, 0.0, 0.0])  # tool +z pointing down


def touch_cube_top(world):
    e = world.effector
    with world_lock(world):
        e.move((0.0, 0.0, 0.2), DOWN_Q, 0.5, False, world.obstacles())
        out = e.move((0.0, 0.0, 0.0), DOWN_Q, 0.2, True, world.obstacles())
    assert out.hit


def started(dev):
    dev.configure()
    dev.activate()
    return dev


def test_epick_driver_seals_on_the_cube_and_lets_it_go(cube_world):
    world = cube_world()
    touch_cube_top(world)
    em = EPickEmulator(SimSuctionModel(world)).start()
    cup = started(EPickSuctionCup("suction", em.url, timeout=0.5))
    try:
        r = cup.on()
        assert r.on and r.sealed and r.vacuum_kpa > 40
        assert world.held_object() == "cube"
        with world_lock(world):
            world.effector.move((0.0, 0.0, 0.3), DOWN_Q, 0.5, False, world.obstacles())
        assert cup.reading().sealed and world.position("cube")[2] > 0.2
        r = cup.release()
        assert not r.on and not r.sealed
        assert world.held_object() is None
    finally:
        cup.close()
        em.stop()


def test_epick_driver_on_porous_material_reports_no_seal(cube_world):
    world = cube_world(porous=True)
    touch_cube_top(world)
    em = EPickEmulator(SimSuctionModel(world)).start()
    cup = started(EPickSuctionCup("suction", em.url, timeout=0.5))
    try:
        r = cup.on()
        assert r.on and not r.sealed and cup.last_fault == "porous material detected"
        assert world.held_object() is None
    finally:
        cup.close()
        em.stop()


def test_mtsics_driver_reads_the_totes_mass(cube_world):
    world = cube_world(mass=0.1)
    tote = MTSICSEmulator(SimScaleModel(world, "tote")).start()
    bin_a = MTSICSEmulator(SimScaleModel(world, "bin-a")).start()
    scales = [started(MTSICSScale(n, em.url, timeout=0.5)) for n, em in (("tote_scale", tote), ("bin_a_scale", bin_a))]
    try:
        r = scales[0].reading()
        assert r.grams == pytest.approx(100.0, abs=0.01) and r.stable
        assert scales[1].reading().grams == pytest.approx(0.0, abs=0.01)
        scales[0].tare()
        assert scales[0].reading().grams == pytest.approx(0.0, abs=0.01)
    finally:
        for s in scales:
            s.close()
        tote.stop()
        bin_a.stop()


def test_canopen_driver_reads_the_totes_mass(cube_world):
    world = cube_world(mass=0.25)
    channel = f"pf-{uuid.uuid4().hex[:8]}"
    em = CANopenScaleEmulator(SimScaleModel(world, "tote"), channel=channel, node_id=3, period=0.01).start()
    s = started(CANopenScale("tote_scale", channel, interface="virtual", node_id=3, period=0.01, stale_periods=50))
    try:
        assert s.reading().grams == pytest.approx(250.0, abs=0.01)
        touch_cube_top(world)
        with world_lock(world):
            world.effector.activate_suction(world.masses(), world.porous())
            world.effector.move((0.0, 0.0, 0.3), DOWN_Q, 0.5, False, world.obstacles())
        end = time.monotonic() + 2.0
        while s.reading().grams > 0.01 and time.monotonic() < end:
            time.sleep(0.005)
        assert s.reading().grams == pytest.approx(0.0, abs=0.01)  # the cube left the tote
    finally:
        s.close()
        em.stop()


def test_robotiq_driver_on_the_gripper_model(cube_world):
    # the world's jaws over the 5 cm cube: the driver's close stops on it, the world's physics decides
    world = cube_world()
    jaws = world.jaws
    down = (1.0, 0.0, 0.0, 0.0)
    jaws.teleport((0.0, 0.0, 0.3), down)
    jaws.open(steps=120)
    jaws.move((0.0, 0.0, 0.035), down, 0.3, False)
    em = RobotiqGripperEmulator(SimGripperModel(world), max_width=jaws.max_width, motion_s=0.01).start()
    g = started(RobotiqGripper("gripper", em.url, timeout=0.5, max_width=jaws.max_width))
    try:
        r = g.close_jaws()
        assert r.object_detected and r.width == pytest.approx(0.05, abs=0.004)
        assert jaws.between_fingers() == [world.body_of("cube")]
        r = g.open()
        assert not r.object_detected and r.width == pytest.approx(jaws.max_width, abs=0.001)
        assert jaws.width() == pytest.approx(jaws.max_width, abs=0.003)
    finally:
        g.close()
        em.stop()


def test_robotiq_driver_on_the_state_model_without_a_world():
    em = RobotiqGripperEmulator(SimGripperModel(None, object_width=0.05), motion_s=0.01).start()
    g = started(RobotiqGripper("gripper", em.url, timeout=0.5))
    try:
        r = g.close_jaws()
        assert r.object_detected and r.width == pytest.approx(0.05, abs=0.0004)
        r = g.open()
        assert not r.object_detected and r.width == pytest.approx(0.085)
    finally:
        g.close()
        em.stop()


def test_one_lock_per_world(cube_world):
    a, b = cube_world(), cube_world()
    assert world_lock(a) is world_lock(a)
    assert world_lock(a) is not world_lock(b)


def test_scale_model_refuses_an_unknown_bin(cube_world):
    with pytest.raises(KeyError):
        SimScaleModel(cube_world(), "bin-z")
