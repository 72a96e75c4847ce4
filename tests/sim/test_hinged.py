"""Flat deformable items as pieces on hinges: where they are cut, the pieces' meshes, and
what a user of the sim relies on: a cloth lifted by the cup sags and sheds what lay on
it inside the tote, the piece the cup holds stays on the cup, and a piece caught under
something pulls off the cup instead of dragging the item along."""
import numpy as np
import pytest

from sim.arc_items import default_items_folder, item_spec, read_items
from sim.hinged import body_aabb, hinge_plan
from sim.layout import default_layout
from sim.meshes import TexturedMesh, slab
from sim.pb import p
from sim.world import SimWorld

ITEMS = default_items_folder()
needs_items = pytest.mark.skipif(not ITEMS.is_dir(), reason=f"ARC items not found at {ITEMS} (set PICKFIRST_ARC_DATA)")
DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # the cup pointing down


def test_flat_deformable_items_are_cut_across_their_longest_side():
    cloth = hinge_plan((0.403, 0.215, 0.037), "deformable")  # the table cloth's scan, x longest
    assert (cloth.axis, cloth.hinge_axis, cloth.pieces, cloth.base) == (0, 1, 3, 1)
    assert cloth.cuts == pytest.approx((-0.2015, -0.0672, 0.0672, 0.2015), abs=1e-4)
    towel = hinge_plan((0.169, 0.182, 0.036), "deformable")  # the face cloth: y longest, two pieces
    assert (towel.axis, towel.hinge_axis, towel.pieces, towel.base) == (1, 0, 2, 0)
    assert towel.hinge(1) == pytest.approx(0.0)
    assert hinge_plan((0.136, 0.217, 0.123), "deformable") is None  # the bath sponge: bulky
    assert hinge_plan((0.403, 0.215, 0.037), "book") is None  # flat, but rigid


def test_a_slab_cuts_the_triangles_that_cross_its_planes():
    square = TexturedMesh(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=float),
                          np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float),
                          np.array([[0, 1, 2], [0, 2, 3]]), np.array([[0, 1, 2], [0, 2, 3]]),
                          np.zeros(2, dtype=np.int64), ["m"])
    part = slab(square, 0, 0.25, 0.5)
    tri = part.vertices[part.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    assert area == pytest.approx(0.25)
    assert part.vertices[:, 0].min() == pytest.approx(0.25) and part.vertices[:, 0].max() == pytest.approx(0.5)
    assert np.allclose(part.uvs[:, 0], part.vertices[:, 0])  # texture coordinates interpolated on the cut


@pytest.fixture
def cloth_world():
    items = read_items()
    world = SimWorld(default_layout(), [], seed=0, settle_steps=0)
    world.add_object(item_spec(items.get("table_cloth")), (0.0, 0.0, 0.05), settle_steps=240)
    yield world, items
    world.close()


def _seal_at(world: SimWorld, x: float):
    cloth = world.body_of("table_cloth")
    top = body_aabb(world.client, cloth)[1][2]
    world.effector.teleport((x, 0.0, top + 0.05), DOWN)
    assert world.effector.move((x, 0.0, top - 0.03), DOWN, 0.05, True, world.obstacles()).hit
    seal = world.activate_suction()
    assert seal.sealed, seal.reason
    return cloth


def _hinge_degrees(world: SimWorld, body: int) -> list[float]:
    return [abs(np.degrees(p.getJointState(body, j, physicsClientId=world.client)[0]))
            for j in range(p.getNumJoints(body, physicsClientId=world.client))]


@needs_items
def test_the_table_cloth_is_three_pieces_of_its_weight_and_length(cloth_world):
    world, items = cloth_world
    cloth = world.body_of("table_cloth")
    assert p.getNumJoints(cloth, physicsClientId=world.client) == 2
    masses = [p.getDynamicsInfo(cloth, link, physicsClientId=world.client)[0] for link in (-1, 0, 1)]
    assert sum(masses) == pytest.approx(items.get("table_cloth").weight)
    lo, hi = body_aabb(world.client, cloth)
    assert hi[0] - lo[0] == pytest.approx(0.41, abs=0.02)  # lying flat, as long as the item (and a margin)
    middle = np.subtract(*p.getAABB(cloth, -1, physicsClientId=world.client)[::-1])
    assert middle[0] == pytest.approx(0.40 / 3, abs=0.02)
    assert max(_hinge_degrees(world, cloth)) < 10  # it lies flat on the floor
    assert world.contents("tote") == ["table_cloth"]


@needs_items
def test_a_cloth_lifted_by_its_middle_sags_and_sheds_what_lay_on_its_end(cloth_world):
    world, items = cloth_world
    top = body_aabb(world.client, world.body_of("table_cloth"))[1][2]
    world.add_object(item_spec(items.get("crayons")), (0.14, 0.0, top + 0.04), settle_steps=240)
    assert sorted(world.contents("tote")) == ["crayons", "table_cloth"]
    cloth = _seal_at(world, 0.0)
    world.effector.move((0.0, 0.0, 0.35), DOWN, 0.1, False, world.obstacles())
    world.step(60)
    assert world.held_object() == "table_cloth"
    assert min(_hinge_degrees(world, cloth)) > 45  # both ends hang
    assert world.contents("tote") == ["crayons"]  # the rider stayed in the tote
    assert world.position("table_cloth")[2] == pytest.approx(0.35 - 0.02, abs=0.02)


@needs_items
def test_the_piece_the_cup_holds_stays_on_the_cup_and_the_rest_hangs(cloth_world):
    world, _ = cloth_world
    cloth = _seal_at(world, 0.15)  # the end piece
    world.effector.move((0.15, 0.0, 0.40), DOWN, 0.1, False, world.obstacles())
    world.effector.move((0.45, 0.0, 0.40), DOWN, 0.3, False, world.obstacles())
    world.step(120)
    assert world.held_object() == "table_cloth"
    end = np.asarray(p.getLinkState(cloth, 1, physicsClientId=world.client)[0])
    assert np.linalg.norm(end[:2] - (0.45, 0.0)) < 0.02 and end[2] == pytest.approx(0.38, abs=0.02)
    hinge_to_centre = 0.40 / 6
    assert end[2] - world.position("table_cloth")[2] > hinge_to_centre * np.sin(np.radians(45))  # the middle hangs
    assert world.effector.vacuum_kpa() > 50


@needs_items
def test_a_piece_caught_under_something_pulls_off_the_cup(cloth_world):
    world, _ = cloth_world
    cloth = _seal_at(world, 0.0)
    pos, orn = p.getLinkState(cloth, 0, physicsClientId=world.client)[:2]
    p.createConstraint(cloth, 0, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos,  # caught: held fast
                       childFrameOrientation=orn, physicsClientId=world.client)
    world.effector.move((0.0, 0.0, 0.35), DOWN, 0.1, False, world.obstacles())
    world.step(60)
    assert world.held_object() is None
    assert world.effector.vacuum_kpa() < 20  # the open cup, as a real one that lost its seal
    assert world.position("table_cloth")[2] < 0.1


@needs_items
def test_a_cloth_carried_at_travel_speed_stays_on_the_cup(cloth_world):
    """pybullet's constraint trails a moving cup by a few steps (1.7 cm at 1 m/s): that lag
    is not a cloth pulling off (lifts at travel speed lost every cloth they carried)."""
    world, _ = cloth_world
    _seal_at(world, 0.0)
    world.effector.move((0.0, 0.0, 0.35), DOWN, 0.1, False, world.obstacles())
    world.effector.move((0.6, 0.0, 0.35), DOWN, 1.5, False, world.obstacles())
    world.step(30)
    assert world.held_object() == "table_cloth"
    assert world.position("table_cloth")[0] == pytest.approx(0.6, abs=0.01)
