"""Fixtures for the perception tests: the real ARC 2017 two-view scene (skipped if absent)."""
from __future__ import annotations

import pytest

from perception_scenes import ARC_DATA


@pytest.fixture(scope="session")
def arc_two_view():
    """(views, backgrounds, bounds) of the real ARC two-view bin scene, or skip."""
    from perception.geometry import arc_bin_bounds, load_arc_bin_position, load_arc_view

    folder = ARC_DATA / "two-view-bin"
    if not (folder / "input-0.depth.png").is_file():
        pytest.skip(f"ARC 2017 sample data not found at {folder} (expected shared/ beside the repo)")
    views = [load_arc_view(folder, f"input-{i}") for i in (0, 1)]
    backgrounds = [load_arc_view(folder, f"background-{i}") for i in (0, 1)]
    return views, backgrounds, arc_bin_bounds(load_arc_bin_position(folder))
