"""The seal model: suction holds only where the physics of a cup would."""
import numpy as np
import pytest

from trees.motion import orientation_for_axis

DOWN = np.array([0.0, 0.0, -1.0])


def touch_and_suck(world, xy, axis=DOWN):
    """Guarded approach along `axis` to the point above `xy`, then vacuum on."""
    e = world.effector
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    q = orientation_for_axis(axis)
    target = np.array([xy[0], xy[1], 0.03])
    e.move(target - 0.15 * axis, q, 0.5, False, world.obstacles())
    out = e.move(target + 0.05 * axis, q, 0.2, True, world.obstacles())
    assert out.hit, "the guarded approach should touch the cube"
    return e.activate_suction(world.masses(), world.porous())


def test_flat_top_seals_and_lifts(cube_world):
    world = cube_world()
    seal = touch_and_suck(world, (0.0, 0.0))
    assert seal.sealed and seal.reason == "ok"
    assert seal.vacuum_kpa > 40
    e = world.effector
    e.move((0.0, 0.0, 0.4), e.orientation, 0.5, False, world.obstacles())
    assert world.held_object() == "cube"
    assert world.position("cube")[2] > 0.3
    assert world.contents("tote") == []


def test_porous_material_never_seals(cube_world):
    world = cube_world(porous=True)
    seal = touch_and_suck(world, (0.0, 0.0))
    assert not seal.sealed and seal.reason == "porous"
    assert world.held_object() is None


def test_cup_over_an_edge_leaks(cube_world):
    world = cube_world()
    seal = touch_and_suck(world, (0.02, 0.0))  # the 1.5 cm lip overhangs the 2.5 cm half-width
    assert not seal.sealed and seal.reason == "edge"


def test_steep_approach_does_not_seal(cube_world):
    world = cube_world()
    tilted = np.array([np.sin(np.deg2rad(50)), 0.0, -np.cos(np.deg2rad(50))])
    seal = touch_and_suck(world, (0.0, 0.0), axis=tilted)
    assert not seal.sealed and seal.reason in ("angle", "edge")


def test_heavy_object_far_from_its_centre_of_mass_peels(cube_world):
    world = cube_world(mass=1.0, scale=3.0)  # 15 cm cube, 1 kg (the ARC hand weight is 0.95 kg)
    world.set_pose("cube", (0.0, 0.0, 0.08))
    e = world.effector
    q = orientation_for_axis(DOWN)
    for x, expect in ((0.0, True), (0.055, False)):
        e.move((x, 0.0, 0.35), q, 0.5, False, world.obstacles())
        out = e.move((x, 0.0, 0.0), q, 0.2, True, world.obstacles())
        assert out.hit
        seal = e.activate_suction(world.masses(), world.porous())
        assert seal.sealed is expect, seal
        if not expect:
            assert seal.reason == "torque" and seal.torque > 0.35 * seal.vacuum_kpa / 60.0
        e.release()
        world.step(60)
        world.set_pose("cube", (0.0, 0.0, 0.08))


def test_suction_without_contact_reports_no_vacuum(cube_world):
    world = cube_world()
    e = world.effector
    e.move((0.2, 0.1, 0.3), orientation_for_axis(DOWN), 0.5, False, world.obstacles())
    seal = e.activate_suction(world.masses(), world.porous())
    assert not seal.sealed and seal.reason == "no-contact"
    assert seal.vacuum_kpa == pytest.approx(e.cup.open_vacuum_kpa) and seal.vacuum_kpa < 2.0  # the open cup


def test_vacuum_falls_by_degrees_and_no_cause_has_a_level_of_its_own(cube_world):
    """Over an edge, tilted, porous: each a range of vacuum that overlaps the others, so
    the level tells how much air leaks, not why."""
    levels: dict[str, list[float]] = {"edge": [], "tilt": [], "porous": []}
    for k in range(6):
        world = cube_world()
        levels["edge"].append(touch_and_suck(world, (0.0142 + 0.0012 * k, 0.0)).vacuum_kpa)
        world = cube_world()
        t = np.deg2rad(33 + 3 * k)
        levels["tilt"].append(touch_and_suck(world, (0.0, 0.0), axis=(np.sin(t), 0.0, -np.cos(t))).vacuum_kpa)
    for scale in (1.0, 1.6):
        world = cube_world(porous=True, scale=scale)
        world.set_pose("cube", (0.0, 0.0, 0.03 * scale))
        levels["porous"].append(touch_and_suck(world, (0.0, 0.0)).vacuum_kpa)
    for values in levels.values():
        assert all(0.5 < v < 15.0 for v in values), levels  # a partial vacuum, never a seal
    for name in ("edge", "tilt"):
        assert max(levels[name]) - min(levels[name]) > 1.0, levels  # by degrees, not one code
    for v in levels["porous"]:  # a porous top reads like some edge and some tilt
        assert min(levels["edge"]) < v < max(levels["edge"]) and min(levels["tilt"]) < v < max(levels["tilt"]), levels
