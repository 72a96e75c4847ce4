import pytest

from sim.layout import default_layout
from sim.objects import ObjectSpec, data_path
from sim.world import SimWorld


def cube(name: str = "cube", mass: float = 0.1, porous: bool = False, scale: float = 1.0) -> ObjectSpec:
    return ObjectSpec(name=name, urdf=data_path("cube_small.urdf"), mass=mass, color=(0.8, 0.2, 0.2),
                      porous=porous, scale=scale)


@pytest.fixture
def cube_world():
    """An empty cell but for one 5 cm cube lying flat in the middle of the tote."""
    def make(**kwargs) -> SimWorld:
        world = SimWorld(default_layout(), [cube(**kwargs)], seed=1, settle_steps=60)
        world.set_pose("cube", (0.0, 0.0, 0.03))
        made.append(world)
        return world

    made: list[SimWorld] = []
    yield make
    for w in made:
        w.close()
