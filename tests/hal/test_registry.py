"""Backends by name, as python-can registers interfaces."""
import numpy as np
import pytest

from hal import registry
from hal.interfaces import Scale
from hal.types import ScaleReading


class FakeScale(Scale):
    OPTIONS = {}

    @classmethod
    def from_config(cls, name, options, context):
        return cls(name)

    def _reading(self):
        return ScaleReading(0.0, True, 0.0)

    def _tare(self):
        pass

    def _zero(self):
        pass


def test_builtin_sim_backends_are_found_for_every_role():
    for role in ("arm", "suction", "gripper", "scale", "camera", "catalog", "ground_truth"):
        assert "sim" in registry.available(role)
        cls = registry.lookup(role, "sim")
        assert issubclass(cls, registry.ROLES[role])


def test_register_by_class_and_by_path(monkeypatch):
    monkeypatch.setattr(registry, "_registered", {})
    registry.register("scale", "fake", FakeScale)
    assert registry.lookup("scale", "fake") is FakeScale
    registry.register("scale", "fake-path", f"{__name__}:FakeScale")
    assert registry.lookup("scale", "fake-path") is FakeScale
    assert {"fake", "fake-path", "sim"} <= set(registry.available("scale"))


def test_wrong_role_and_unknown_names():
    with pytest.raises(ValueError, match="unknown role"):
        registry.register("teleporter", "x", FakeScale)
    with pytest.raises(KeyError):
        registry.lookup("arm", "no-such-backend")


def test_a_class_of_the_wrong_role_is_refused(monkeypatch):
    monkeypatch.setattr(registry, "_registered", {})
    registry.register("arm", "scale-pretending", FakeScale)
    with pytest.raises(TypeError, match="is FakeScale, not a subclass of Arm"):
        registry.lookup("arm", "scale-pretending")


def test_entry_points_are_read(monkeypatch):
    class EP:
        name = "scale.from-plugin"
        value = f"{__name__}:FakeScale"

    monkeypatch.setattr(registry, "entry_points", lambda group: [EP()] if group == "pickfirst.hal" else [])
    assert registry.lookup("scale", "from-plugin") is FakeScale


def test_a_location_covers_the_points_over_its_opening_only():
    bin_b = registry.LocationInfo("bin-b", "storage", (0.0, -0.5, 0.0), (0.6, 0.3), 0.12)
    assert bin_b.covers((0.29, -0.36)) and bin_b.covers(np.array([-0.3, -0.649, 0.4]))  # an edge counts, z is ignored
    assert not bin_b.covers((0.31, -0.5)) and not bin_b.covers((0.0, -0.3))  # beyond a wall
