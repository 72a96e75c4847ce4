"""Tool-pose geometry the tree's motions are built from."""
import numpy as np
import pytest

from trees.motion import DOWN, DOWN_ORIENTATION, orientation_for_axis, tool_axis, turned_about_z


@pytest.mark.parametrize("axis", [(0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (0.3, -0.2, -0.9), (0.0, 0.7, 0.7)])
def test_the_tool_axis_of_an_orientation_is_the_approach_it_was_made_for(axis):
    a = np.asarray(axis) / np.linalg.norm(axis)
    assert tool_axis(orientation_for_axis(a)) == pytest.approx(a, abs=1e-9)


@pytest.mark.parametrize("lean_deg", [0.0, 90.0, 180.0, 270.0, 30.0])
def test_an_approach_off_vertical_is_only_that_much_turned_from_pointing_down(lean_deg):
    """Turning to point down on the way up must only level the held object, whichever way
    the approach leaned: a turn about the cup's axis swings a long object through its
    neighbours (a table cloth swept two over the tote's wall)."""
    tilt, lean = np.radians(25.0), np.radians(lean_deg)
    a = np.array([np.sin(tilt) * np.cos(lean), np.sin(tilt) * np.sin(lean), -np.cos(tilt)])
    q = np.asarray(orientation_for_axis(a))
    turn = 2.0 * np.arccos(min(1.0, abs(float(np.dot(q, DOWN_ORIENTATION)))))
    assert turn == pytest.approx(tilt, abs=1e-9)
    assert tool_axis(q) == pytest.approx(a, abs=1e-9)


def test_turning_about_z_keeps_the_axis_and_turns_the_jaws():
    q = turned_about_z(DOWN_ORIENTATION, np.pi / 2)
    assert tool_axis(q) == pytest.approx(DOWN, abs=1e-9)
    assert 2.0 * np.arccos(min(1.0, abs(float(np.dot(q, DOWN_ORIENTATION))))) == pytest.approx(np.pi / 2)
