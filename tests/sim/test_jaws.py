"""The parallel-jaw gripper holds by friction and finger force, not by decree."""
import numpy as np
import pytest

from sim.jaws import FINGER_SIZE, JawGripper
from sim.motion_profile import fractions
from sim.pb import p

DOWN = p.getQuaternionFromEuler([np.pi, 0, 0])


@pytest.fixture
def jaws_over_cube(cube_world):
    def make(mass=0.1, friction=1.0):
        world = cube_world(mass=mass)
        p.changeDynamics(world.body_of("cube"), -1, lateralFriction=friction, physicsClientId=world.client)
        g = JawGripper(world.client, 1 / 240, start=(0.0, 0.0, 0.4))
        g.open(steps=240)
        return world, g
    return make


def grasp_and_lift(world, g, x=0.0):
    g.move((x, 0.0, 0.035), DOWN, 0.3, False)
    closed = g.close()
    g.move((x, 0.0, 0.3), DOWN, 0.3, False)
    return closed


def test_fully_open_is_the_max_width(jaws_over_cube):
    world, g = jaws_over_cube()
    assert g.reading().width == pytest.approx(g.max_width, abs=0.002)


def test_a_centred_grasp_lifts_the_cube_with_the_cube_width_between_the_fingers(jaws_over_cube):
    world, g = jaws_over_cube()
    closed = grasp_and_lift(world, g)
    assert closed.object_detected and closed.width == pytest.approx(0.05, abs=0.004)
    assert world.position("cube")[2] > 0.2
    assert g.between_fingers() == [world.body_of("cube")]
    assert g.reading().object_detected


def test_closing_on_nothing_closes_fully(jaws_over_cube):
    world, g = jaws_over_cube()
    closed = grasp_and_lift(world, g, x=0.2)  # beside the cube
    assert not closed.object_detected and closed.width < 0.004
    assert world.position("cube")[2] < 0.05


def test_friction_decides_whether_a_heavy_object_stays(jaws_over_cube):
    world, g = jaws_over_cube(mass=1.0, friction=1.0)
    grasp_and_lift(world, g)
    assert world.position("cube")[2] > 0.2  # 100 N on each side at friction 1.0 holds 1 kg easily
    world, g = jaws_over_cube(mass=1.0, friction=0.03)
    grasp_and_lift(world, g)
    assert world.position("cube")[2] < 0.05  # 2 x 100 N x 0.03 = 6 N < 9.8 N: it slips out on the way up
    assert g.reading().width < 0.004


def test_a_stroke_ends_when_the_fingers_stop_not_after_its_longest_time(jaws_over_cube):
    # a real gripper reports its motion done when the fingers stop; 240 steps is only the cap
    world, g = jaws_over_cube()
    before = g.steps
    g.close()  # on nothing: 11 cm at 2 x 0.2 m/s is about 0.3 s (66 steps)
    closing = g.steps - before
    before = g.steps
    g.open()
    opening = g.steps - before
    assert 50 < closing < 120 and 50 < opening < 120
    g.move((0.0, 0.0, 0.035), DOWN, 0.3, False)
    before = g.steps
    closed = g.close()  # on the cube: stops after 3 cm, then squeezes 0.1 s more
    assert closed.object_detected and g.steps - before < closing + 24


def test_a_move_ends_once_the_palm_has_caught_up_with_its_target(jaws_over_cube):
    world, g = jaws_over_cube()
    goal = (0.1, 0.05, 0.3)
    profile = len(list(fractions(float(np.linalg.norm(np.subtract(goal, g.position))), 0.0, 0.3, g.time_step,
                                 None, smooth=True)))
    before = g.steps
    g.move(goal, DOWN, 0.3, False)
    where = p.getBasePositionAndOrientation(g.body, physicsClientId=world.client)[0]
    assert np.linalg.norm(np.subtract(where, goal)) < 1e-3
    assert g.steps - before < profile + 30  # 30 steps is the most it waits to catch up


@pytest.mark.parametrize("seed", [100, 101, 102])
def test_a_thin_product_squeezed_on_the_floor_does_not_sink_into_it(seed):
    """Closing on the flashlight lying in the tote: with pybullet's rigid contacts it went 6
    to 19 mm into the floor slab under the 100 N fingers (out of the cameras' view and the
    fingers' reach once let go); products now give as packaging does (a few mm at most)."""
    from sim.arc_items import item_spec, read_items
    from sim.layout import default_layout
    from sim.world import SimWorld
    from trees.primitives import jaw_orientation

    world = SimWorld(default_layout(), [item_spec(read_items().get("flashlight"))], seed=seed, settle_steps=240)
    try:
        body = world.body_of("flashlight")
        lo, hi = p.getAABB(body, physicsClientId=world.client)
        across_x = hi[0] - lo[0] < hi[1] - lo[1]
        centre = ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2)
        q = jaw_orientation(0.0 if across_x else np.pi / 2)
        jaws = world.jaws
        jaws.teleport((*centre, hi[2] + 0.1), q)
        jaws.open(min(hi[0] - lo[0], hi[1] - lo[1]) + 0.02)
        jaws.move((*centre, max(0.004, hi[2] - 0.03)), q, 0.15, True)
        assert jaws.close().object_detected
        lowest = min(c[5][2] for c in p.getContactPoints(bodyA=body, physicsClientId=world.client))
        assert lowest > -0.005  # the tote's floor is at z = 0
    finally:
        world.close()
