"""What the suction-held object pushes moves as fast as a push can move it, no faster."""
import numpy as np
import pytest

from sim.layout import default_layout
from sim.pb import p
from sim.world import SimWorld
from trees.motion import DOWN_ORIENTATION

from conftest import cube


@pytest.fixture
def two_cubes():
    world = SimWorld(default_layout(), [cube("big", mass=0.3, scale=3.0), cube("small", mass=0.03)], seed=1,
                     settle_steps=60)
    world.set_pose("big", (0.0, 0.0, 0.08))
    world.set_pose("small", (0.27, 0.0, 0.03))  # against the tote's +x wall
    yield world
    world.close()


def test_an_object_squeezed_by_the_held_one_is_not_shot_out(two_cubes):
    """The held 15 cm cube is carried at 5 cm/s over a 5 cm cube lying against the wall:
    squeezed between it, the floor and the wall, the small cube must get out of the way at
    about the push's speed (Bullet's impulse for the overlap of a placed body shot it out
    at 4.4 m/s)."""
    world = two_cubes
    e = world.effector
    e.move((0.0, 0.0, 0.35), DOWN_ORIENTATION, 0.5, False, world.obstacles())
    assert e.move((0.0, 0.0, 0.0), DOWN_ORIENTATION, 0.2, True, world.obstacles()).hit
    assert e.activate_suction(world.masses(), world.porous()).sealed
    e.move((0.0, 0.0, 0.17), e.orientation, 0.05, False, world.obstacles())  # its bottom 2 cm off the floor
    small, fastest = world.body_of("small"), 0.0
    for _ in e.move_steps((0.25, 0.0, e.position[2]), e.orientation, 0.05, False, world.obstacles()):
        fastest = max(fastest, float(np.linalg.norm(p.getBaseVelocity(small, physicsClientId=world.client)[0])))
    assert world.held_object() == "big"
    assert 0.05 < fastest < 1.0  # pushed, not fired
    assert world.contents("tote") == ["small"]
