"""The sim arm's two tools: a change parks one and puts the other where the first was;
the HAL gripper drives the physical jaws; ground truth sees what either tool holds."""
import numpy as np
import pytest

from executive.cell_builder import build_cell
from executive.config import DEFAULT_DEPLOYMENT, load_deployment
from hal.errors import DeviceFault
from hal.types import Pose
from sim.objects import ObjectSpec, data_path
from sim.world import PARK_POSITION

DOWN = (1.0, 0.0, 0.0, 0.0)


@pytest.fixture
def cell():
    c = build_cell(load_deployment(DEFAULT_DEPLOYMENT), {"objects": 0, "seed": 1, "object_set": "blobs", "camera_noise": False})
    c.start()
    world = c.arm.world
    world.add_object(ObjectSpec("cube", data_path("cube_small.urdf"), 0.1, (0.8, 0.2, 0.2)), (0.0, 0.0, 0.03))
    yield c
    c.close()


def test_a_tool_change_swaps_the_tools_at_the_same_pose(cell):
    arm, world = cell.arm, cell.arm.world
    assert arm.tools() == ("suction", "gripper") and arm.tool == "suction"
    here = arm.move_to(Pose.from_arrays((0.1, 0.0, 0.4), DOWN))
    t0 = world.time
    arm.set_tool("gripper")
    assert arm.tool == "gripper" and world.time - t0 >= 1.0
    assert arm.pose().distance_to(here) < 1e-6
    assert np.allclose(world.effector.position, PARK_POSITION)
    with pytest.raises(ValueError, match="no tool 'spatula'"):
        arm.set_tool("spatula")


def test_the_hal_gripper_grasps_and_lifts_the_cube_and_ground_truth_sees_it(cell):
    arm, gripper, world = cell.arm, cell.gripper, cell.arm.world
    arm.set_tool("gripper")
    gripper.open()
    arm.move_to(Pose.from_arrays((0.0, 0.0, 0.3), DOWN))
    hit = arm.guarded_move(Pose.from_arrays((0.0, 0.0, 0.015), DOWN), 0.15)
    assert not hit.hit  # the open fingers pass either side of the cube
    reading = gripper.close_jaws()
    assert reading.object_detected and reading.width == pytest.approx(0.05, abs=0.004)
    arm.move_to(Pose.from_arrays((0.0, 0.0, 0.3), DOWN))
    assert cell.ground_truth.held_object() == "cube" == cell.ground_truth.last_picked()
    assert "cube" not in cell.ground_truth.contents("tote")
    with pytest.raises(DeviceFault, match="holds an object"):
        arm.set_tool("suction")  # a tool change would drop it
    arm.recover()
    gripper.open()
    world.step(240)
    assert cell.ground_truth.held_object() is None and "cube" in cell.ground_truth.contents("tote")


def test_closing_on_nothing_reports_no_object(cell):
    cell.arm.set_tool("gripper")
    cell.arm.move_to(Pose.from_arrays((0.15, 0.1, 0.05), DOWN))
    reading = cell.gripper.close_jaws()
    assert not reading.object_detected and reading.width < 0.004
