"""The sensor models: a load cell that settles and rings, an SR300-like camera; the HAL's
wait for a stable weight."""
import numpy as np
import pytest

from hal.interfaces import Scale
from hal.types import ScaleReading
from sim.sensors import DEPTH_SIGMA_M, ScaleSensor, rgbd_sensor, suction_sensor


def test_a_scale_is_unstable_while_it_settles_and_rings_down_to_the_load():
    s = ScaleSensor(np.random.default_rng(1), noise_grams=0.0, drift_grams_per_s=0.0, settle_s=1.2)
    s.read(100.0, -10.0)
    assert s.read(100.0, 0.0) == (100.0, True)
    grams, stable = s.read(300.0, 1.0)  # 200 g landed at t = 1 s
    assert not stable and grams == pytest.approx(300.0 + 0.25 * 200.0)  # overshoot
    assert not s.read(300.0, 2.1)[1]  # still within settle_s
    grams, stable = s.read(300.0, 2.3)
    assert stable and abs(grams - 300.0) < 0.25 * 200.0 * np.exp(-1.3 / 0.35) + 1e-9


def test_a_scale_touched_by_the_tool_or_with_moving_contents_is_unstable():
    s = ScaleSensor(np.random.default_rng(2), noise_grams=0.0, drift_grams_per_s=0.0, touch_grams=25.0)
    s.read(50.0, -10.0)
    assert s.read(50.0, 0.0, touched=False, still=True)[1]
    grams, stable = s.read(50.0, 0.1, touched=True)
    assert not stable and grams != 50.0
    assert not s.read(50.0, 0.2, still=False)[1]


def test_scale_noise_and_drift_are_of_the_documented_size():
    s = ScaleSensor(np.random.default_rng(3), noise_grams=1.0, drift_grams_per_s=0.0)
    s.read(0.0, -10.0)
    readings = np.array([s.read(0.0, t)[0] for t in np.linspace(0, 1, 400)])
    assert 0.8 < readings.std() < 1.2
    drifting = ScaleSensor(np.random.default_rng(4), noise_grams=0.0, drift_grams_per_s=0.01)
    assert drifting.read(0.0, 300.0)[0] == pytest.approx(drifting.drift_rate * 300.0)


class SettlingScale(Scale):
    """A scale that settles after `settle_polls` pauses (the HAL's wait, without a world)."""

    def __init__(self, settle_polls: int) -> None:
        super().__init__("scale")
        self.settle_polls, self.paused = settle_polls, 0.0

    def _reading(self) -> ScaleReading:
        return ScaleReading(12.0, self.paused >= self.settle_polls * 0.1 - 1e-9, self.paused)

    def _pass(self, seconds: float):
        self.paused += seconds
        yield 0.0

    def _tare(self) -> None: ...

    def _zero(self) -> None: ...


def started(scale: Scale) -> Scale:
    scale.configure()
    scale.activate()
    return scale


def test_stable_reading_waits_for_the_scale_and_gives_up_at_the_timeout():
    scale = started(SettlingScale(settle_polls=5))
    r = scale.stable_reading(timeout_s=3.0)
    assert r.stable and scale.paused == pytest.approx(0.5)
    slow = started(SettlingScale(settle_polls=100))
    r = slow.stable_reading(timeout_s=1.0)
    assert not r.stable and 1.0 <= slow.paused <= 1.1 + 1e-9  # the last reading, unstable, after the wait
    with pytest.raises(ValueError):
        slow.stable_reading(timeout_s=-1.0)


def test_camera_model_holes_at_edges_dark_and_transparent_and_noise_growing_with_distance():
    h, w = 120, 160
    depth = np.full((h, w), 0.5, np.float32)
    depth[:, w // 2:] = 1.2  # a step: an edge down the middle
    color = np.full((h, w, 3), 180, np.uint8)
    color[:20] = 10  # a dark band
    glass = np.zeros((h, w), bool)
    glass[-20:, :30] = True
    c, d = rgbd_sensor(color, depth, glass, np.random.default_rng(5))
    assert (d[:20] == 0).mean() > 0.4  # dark: the pattern is absorbed
    assert (d[-20:, :30] == 0).mean() > 0.8  # transparent
    edge = d[30:-30, w // 2 - 1:w // 2 + 1]
    assert (edge == 0).mean() > 0.4
    near = d[30:-30, 10:w // 2 - 10]
    far = d[30:-30, w // 2 + 10:-10]
    near, far = near[near > 0] - 0.5, far[far > 0] - 1.2
    assert near.std() == pytest.approx(DEPTH_SIGMA_M[0] + DEPTH_SIGMA_M[1] * 0.25, rel=0.2)
    assert far.std() == pytest.approx(DEPTH_SIGMA_M[0] + DEPTH_SIGMA_M[1] * 1.44, rel=0.2)
    again = rgbd_sensor(color, depth, glass, np.random.default_rng(5))
    np.testing.assert_array_equal(again[1], d)  # deterministic per seed
    assert c.dtype == np.uint8 and np.abs(c.astype(int) - color).mean() > 0.5  # colour noise


def test_the_vacuum_sensor_adds_noise_and_never_reads_below_zero():
    rng = np.random.default_rng(6)
    readings = np.array([suction_sensor(30.0, rng) for _ in range(500)])
    assert 0.3 < readings.std() < 0.5 and abs(readings.mean() - 30.0) < 0.1
    assert min(suction_sensor(0.0, rng) for _ in range(100)) >= 0.0


def test_the_sim_scale_settles_in_simulated_time_after_an_object_lands():
    from executive.cell_builder import build_cell
    from executive.config import DEFAULT_DEPLOYMENT, load_deployment
    from sim.objects import ObjectSpec, data_path

    cell = build_cell(load_deployment(DEFAULT_DEPLOYMENT),
                      {"objects": 0, "seed": 1, "object_set": "blobs", "camera_noise": False})
    cell.start()
    try:
        scale = cell.scale_of("tote")
        world = scale.world
        empty = scale.stable_reading()
        assert empty.stable and abs(empty.grams) < 5.0
        world.add_object(ObjectSpec("cube", data_path("cube_small.urdf"), 0.25, (0.8, 0.2, 0.2)), (0.0, 0.0, 0.1),
                         settle_steps=120)
        landed = world.time
        first = scale.reading()
        assert not first.stable  # it just changed
        r = scale.stable_reading(timeout_s=3.0)
        assert r.stable and r.grams == pytest.approx(empty.grams + 250.0, abs=5.0)
        assert r.timestamp - landed >= scale.settle_s - 0.51  # it waited in sim time for the ringing to settle
    finally:
        cell.close()
