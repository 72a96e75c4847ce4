"""The pybullet cell: deterministic from a seed, cameras consistent with their calibration."""
import numpy as np
import pytest

from sim.layout import default_layout
from sim.objects import default_object_set
from sim.pb import p
from sim.product_images import render_product_images
from sim.render import cam_to_world, intrinsics_matrix
from sim.world import SimWorld
from trees.motion import orientation_for_axis


@pytest.fixture(scope="module")
def world():
    w = SimWorld(default_layout(), default_object_set(3, 4), seed=3)
    yield w
    w.close()


def test_same_seed_same_scene():
    a = SimWorld(default_layout(), default_object_set(5, 4), seed=5)
    b = SimWorld(default_layout(), default_object_set(5, 4), seed=5)
    c = SimWorld(default_layout(), default_object_set(6, 4), seed=6)
    try:
        assert list(a.objects) == list(b.objects)
        for name in a.objects:
            np.testing.assert_array_equal(a.position(name), b.position(name))
        assert list(a.objects) != list(c.objects)
    finally:
        for w in (a, b, c):
            w.close()


def test_objects_settle_inside_the_tote(world):
    assert sorted(world.contents("tote")) == sorted(world.objects)
    assert world.contents("bin-a") == [] and world.contents("bin-b") == []


def test_object_set_names_masses_and_split():
    specs = default_object_set(11, 10)
    assert len({s.name for s in specs}) == 10
    masses = sorted(s.mass for s in specs)
    assert min(np.diff(masses)) >= 0.02 - 1e-9
    assert sum(s.known for s in specs) == 5
    assert sum(s.porous for s in specs) == 1


def test_depth_back_projects_onto_the_objects(world):
    """A pixel's depth, back-projected with K and the pose, lands on the surface seen there."""
    spec = world.cameras["tote-0"]
    color, depth = world.render("tote-0")
    assert color.shape == (spec.height, spec.width, 3) and color.dtype == np.uint8
    assert depth.dtype == np.float32
    K, T = intrinsics_matrix(spec), cam_to_world(spec)
    name = next(iter(world.objects))
    centre = world.position(name)
    cam = np.linalg.inv(T) @ np.append(centre, 1.0)
    u, v = (K @ cam[:3])[:2] / cam[2]
    assert 0 <= u < spec.width and 0 <= v < spec.height
    d = depth[int(round(v)), int(round(u))]
    ray = np.linalg.inv(K) @ np.array([round(u), round(v), 1.0])
    point = (T @ np.append(d * ray, 1.0))[:3]
    assert np.linalg.norm(point - centre) < 0.08  # on the object's surface, near its centre


def test_empty_bin_floor_back_projects_flat_at_its_height(world):
    spec = world.cameras["bin-a-0"]
    _, depth = world.render("bin-a-0")
    K, T = intrinsics_matrix(spec), cam_to_world(spec)
    v, u = np.mgrid[0:spec.height, 0:spec.width]
    rays = np.linalg.inv(K) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    points = (T[:3, :3] @ (rays * depth.ravel()) + T[:3, 3:4]).T
    inner = (np.abs(points[:, 0] - 0.0) < 0.25) & (np.abs(points[:, 1] - 0.5) < 0.15) & (depth.ravel() > 0)
    assert inner.sum() > 0.2 * u.size
    assert np.abs(points[inner, 2]).max() < 0.002  # the bin's floor is at z = 0


def test_guarded_move_stops_at_contact(world):
    e = world.effector
    q = orientation_for_axis(np.array([0.0, 0.0, -1.0]))
    e.move((0.2, 0.9, 0.3), q, 0.5, False, world.obstacles())  # over the bare floor beyond bin-a
    out = e.move((0.2, 0.9, -0.2), q, 0.3, True, world.obstacles())
    assert out.hit
    assert -0.025 < out.position[2] < -0.01  # the floor's top is at z = -0.02
    free = e.move((0.2, 0.9, 0.3), q, 0.3, True, world.obstacles())
    assert not free.hit and np.allclose(free.position, (0.2, 0.9, 0.3))


def test_bin_mass_sums_what_rests_there(world):
    total, still = world.bin_mass("tote")
    assert total == pytest.approx(sum(o.spec.mass for o in world.objects.values()))
    assert world.bin_mass("bin-a")[0] == 0.0


def test_product_images_are_another_domain():
    spec = default_object_set(2, 2)[1]
    images = render_product_images(spec, size=96)
    assert len(images) == 6
    for im in images:
        assert im.shape == (96, 96, 3) and im.dtype == np.uint8
        corner = im[:8, :8].reshape(-1, 3)
        assert corner.std(axis=0).max() < 2.0  # a plain background
        assert (np.abs(im.astype(int) - corner.mean(axis=0)).sum(axis=2) > 40).sum() > 50  # the object


def test_what_a_bin_holds_is_what_rests_on_it_not_what_hangs_above_it():
    w = SimWorld(default_layout(), [], seed=1)
    try:
        block = default_object_set(1, 4)[1]
        w.add_object(block, (0.0, 0.5, 0.3), settle_steps=0)  # above bin-a, inside its walls' box, in the air
        w.step(1)
        assert w.contents("bin-a") == [] and w.bin_mass("bin-a") == (0.0, True)  # above the walls: not landing
        w.step(480)  # two seconds: it has fallen onto the floor
        assert w.contents("bin-a") == [block.name]
        assert w.bin_mass("bin-a") == (pytest.approx(block.mass), True)
        orientation = p.getBasePositionAndOrientation(w.body_of(block.name), physicsClientId=w.client)[1]
        w.set_pose(block.name, w.position(block.name) + np.array([0.0, 0.0, 0.03]), orientation, settle_steps=0)
        w.step(1)  # 3 cm up, inside the walls: about to land, so the load is not still
        assert w.contents("bin-a") == [] and w.bin_mass("bin-a") == (0.0, False)
        w.step(480)
        other = default_object_set(1, 4)[2]
        w.add_object(other, (0.0, 0.5, 0.25), settle_steps=480)  # onto the first: borne by the bin through it
        assert sorted(w.contents("bin-a")) == sorted([block.name, other.name])
        assert w.bin_mass("bin-a")[0] == pytest.approx(block.mass + other.mass)
    finally:
        w.close()


def test_an_object_the_drops_leave_outside_is_laid_into_the_lowest_part_of_the_bin(monkeypatch):
    """The last resort of the scene builder (no drop again left): laid flat 1 cm over the
    lowest surface its footprint fits, not onto the pile it kept bouncing off."""
    monkeypatch.setattr("sim.world.DROP_RETRIES", 0)
    specs = default_object_set(1, 3)
    w = SimWorld(default_layout(), [], seed=1, settle_steps=0)
    try:
        for spec, xy in zip(specs[:2], ((0.2, 0.1), (0.2, 0.1))):  # a small pile in one corner
            w.add_object(spec, (xy[0], xy[1], 0.2), settle_steps=240)
        w.add_object(specs[2], (0.7, 0.0, 0.05), settle_steps=240)  # on the floor beside the tote
        assert specs[2].name not in w.contents("tote")
        w._drop_again_what_is_outside([specs[2]], default_layout().bin("tote"))
        assert specs[2].name in w.contents("tote")
        x, y, z = w.position(specs[2].name)
        assert np.hypot(x - 0.2, y - 0.1) > 0.1  # not onto the pile
        assert z < 0.1  # lying on the floor of the tote
    finally:
        w.close()
