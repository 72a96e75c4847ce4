"""The seal model: suction holds only where the physics of a cup would."""
import cv2
import numpy as np
import pytest

from sim.arc_items import SEAL_TAGS, default_items_folder, item_spec, read_items
from sim.layout import default_layout
from sim.suction_model import SealTag
from sim.world import SimWorld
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


# The marbles' net leaks, its card does not (sim.arc_items.SEAL_TAGS).

ITEMS = default_items_folder()
needs_items = pytest.mark.skipif(not ITEMS.is_dir(), reason=f"ARC items not found at {ITEMS} (set PICKFIRST_ARC_DATA)")
MARBLES_HALF_HEIGHT = 0.0425


def test_a_tag_covers_what_lies_on_its_face_inside_its_corners():
    tag = SealTag(((-0.02, -0.01), (0.02, -0.01), (0.02, 0.01), (-0.02, 0.01)), face_z=0.04)
    points = np.array([[0.0, 0.0, 0.04], [0.019, 0.009, 0.042], [0.021, 0.0, 0.04], [0.0, 0.0, 0.03],
                       [0.0, -0.011, 0.04]])
    assert tag.covers(points).tolist() == [True, True, False, False, False]
    assert tag.scaled(2.0).covers(points * 2.0).tolist() == [True, True, False, False, False]


@needs_items
def test_the_marbles_tag_is_where_their_photo_shows_the_card():
    photo = cv2.imread(str(ITEMS / "marbles" / "top.jpg"))
    hsv = cv2.cvtColor(photo, cv2.COLOR_BGR2HSV)
    paper = (hsv[..., 2] > 170) & (hsv[..., 1] < 40)
    card = np.zeros(photo.shape[:2], np.uint8)
    cv2.fillConvexPoly(card, np.array(SEAL_TAGS["marbles"], np.int32), 1)
    net = (card == 0) & (photo.max(axis=2) > 40)
    assert paper[card > 0].mean() > 0.8 > 0.5 > paper[net].mean()  # white card; the net, marbles and knot around it


@pytest.fixture
def marbles_world():
    worlds: list[SimWorld] = []

    def make(upside_down: bool = False) -> SimWorld:
        spec = item_spec(read_items().get("marbles"))
        world = SimWorld(default_layout(), [], seed=0, settle_steps=0)
        world.add_object(spec, (0.0, 0.0, 0.1), settle_steps=0)
        turn = (1.0, 0.0, 0.0, 0.0) if upside_down else (0.0, 0.0, 0.0, 1.0)
        world.set_pose("marbles", (0.0, 0.0, MARBLES_HALF_HEIGHT), turn)
        world.step(30)
        worlds.append(world)
        return world

    yield make
    for w in worlds:
        w.close()


def _suck_at(world: SimWorld, xy):
    e = world.effector
    q = orientation_for_axis(DOWN)
    e.move((xy[0], xy[1], 0.2), q, 0.5, False, world.obstacles())
    assert e.move((xy[0], xy[1], 0.0), q, 0.2, True, world.obstacles()).hit
    return world.activate_suction()


@needs_items
def test_the_cup_seals_on_the_marbles_card_and_leaks_on_their_net(marbles_world):
    world = marbles_world()
    tag = item_spec(read_items().get("marbles")).seal_tag
    on_card = np.mean(tag.polygon, axis=0)
    seal = _suck_at(world, on_card)
    assert seal.sealed and seal.vacuum_kpa > 40, seal
    world.effector.move((*on_card, 0.35), world.effector.orientation, 0.5, False, world.obstacles())
    assert world.held_object() == "marbles" and world.position("marbles")[2] > 0.25
    for xy in ((-0.04, -0.04), (0.04, 0.04)):  # on the net, clear of the card
        world = marbles_world()
        seal = _suck_at(world, xy)
        assert not seal.sealed and seal.reason == "porous" and seal.vacuum_kpa < 15, (xy, seal)


@needs_items
def test_the_marbles_card_face_down_leaves_nothing_to_seal_on(marbles_world):
    world = marbles_world(upside_down=True)
    tag = item_spec(read_items().get("marbles")).seal_tag
    x, y = np.mean(tag.polygon, axis=0)
    seal = _suck_at(world, (x, -y))  # over where the card lies, under the bag
    assert not seal.sealed and seal.reason == "porous", seal
