"""The tree's side of tools and safety: the tool found by the device it carries, a tool
change planned as a motion, the jaws opened to the gripper's stroke, a held object's box
kept clear from the lift until it is let go, and a refused motion handled as a refusal."""
from __future__ import annotations

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from hal.cell import Cell
from hal.errors import SafetyViolation
from hal.types import GripperReading, Pose, ToolSpec
from perception.types import GRASP_DOWN, GraspProposal
from trees.context import MotionSettings
from trees.primitives import PRIMITIVES
from trees.recovery import create_recovery_tree
from trees.base import TaskBehaviour
from trees.tools import can_grasp, gripping, let_go, let_go_over_a_location, over_location, tool_for, use_tool

from scripted_devices import Jaws, ToolArm
from ticking import run_routine
from ticking import run_to_end


def tool_cell(scripted, change_at=(0.4, 0.0, 0.45)):
    task, _ = scripted()
    arm = ToolArm()
    arm.declare_tools([ToolSpec("cup", "suction"), ToolSpec("fingers", "jaws", change_at=change_at)])
    suction = type(task.cell.suction)(arm)
    cell = Cell({"arm": arm, "suction": suction, "jaws": Jaws()}, task.cell.locations, task.cell.recognition)
    cell.start()
    task.cell = cell
    return task, cell, arm


def test_the_tool_is_found_by_the_device_it_carries_and_changed_where_declared(scripted):
    task, cell, arm = tool_cell(scripted)
    assert tool_for(cell, "suction") == "cup" and tool_for(cell, "gripper") == "fingers" and can_grasp(cell)
    assert not gripping(cell)
    arm.log.clear()
    run_routine(use_tool(cell, "gripper", MotionSettings()))
    assert arm.tool == "fingers" and gripping(cell)
    # up to travel height, over the change spot, down to it, then the change
    assert [p for _, p in arm.log] == [(0.6, 0.0, 0.35), (0.4, 0.0, 0.35), (0.4, 0.0, 0.45)]
    arm.log.clear()
    run_routine(use_tool(cell, "suction", MotionSettings()))  # the cup has no change spot: in place
    assert arm.tool == "cup" and arm.log == []


def test_the_jaws_open_to_the_grippers_stroke_never_a_constant(scripted):
    task, cell, arm = tool_cell(scripted)
    motion = task.motion_settings()
    assert motion.jaw_stroke == 0.085  # the gripper's, not the sim jaws' 0.11
    wide = GraspProposal(np.array([0.0, 0.0, 0.05]), 0.0, 0.10, GRASP_DOWN, 0.9, (0, 0), 0)
    assert PRIMITIVES[GRASP_DOWN].opening(wide, motion) == 0.085
    narrow = GraspProposal(np.array([0.0, 0.0, 0.05]), 0.0, 0.03, GRASP_DOWN, 0.9, (0, 0), 0)
    assert PRIMITIVES[GRASP_DOWN].opening(narrow, motion) == 0.05  # 2 cm wider than the object


def test_a_held_object_is_kept_clear_until_it_is_let_go(scripted):
    task, cell, arm = tool_cell(scripted)
    arm.hold((0.08, 0.08, 0.1))
    # 10 cm hanging below the cup: down to 0.05 m would put it through the floor at -0.01
    with pytest.raises(SafetyViolation, match=r"target \(0.000, 0.000, 0.050\) m is outside every workspace box"):
        arm.move_to(Pose((0.0, 0.0, 0.05), DOWN_Q))
    run_routine(let_go(cell))
    assert arm.held_extent is None
    arm.move_to(Pose((0.0, 0.0, 0.05), DOWN_Q))


DOWN_Q = (1.0, 0.0, 0.0, 0.0)


class MoveOutOfTheCell(TaskBehaviour):
    def step(self):
        yield self.task.cell.arm.start_move_to(Pose((2.0, 0.0, 0.3), DOWN_Q))  # refused: outside the cell
        return Status.SUCCESS


def test_a_refused_motion_is_put_down_not_recovered(scripted):
    py_trees.blackboard.Blackboard.clear()
    task, events = scripted(good_spots=[(0.6, 0.0)])
    task.cell.suction.on()  # holding something at home
    root = py_trees.composites.Selector("root", memory=True, children=[MoveOutOfTheCell("move"),
                                                                        create_recovery_tree()])
    tree = py_trees.trees.BehaviourTree(root)
    tree.setup(task=task)
    assert run_to_end(tree, task)[0] is Status.SUCCESS
    assert [k for k, _ in events] == ["refused", "put_back"]  # no fault, no reconnect
    assert events[0][1]["detail"] == "target (2.000, 0.000, 0.300) m is outside every workspace box (cell)"
    assert task.cell.arm.at.position == (0.6, 0.0, 0.55) and task.cell.suction.calls[-1] == "off"
    assert task.cell.arm.state.value == "active"
    assert py_trees.blackboard.Blackboard.get("/task/refusal") is None


class JawsThatSeeNothing(Jaws):
    """Fingers 1.4 mm apart, under the detection threshold (a glove pinched by an edge); each
    opening notes where the arm was."""

    def __init__(self, arm):
        super().__init__()
        self.arm, self.opened_at = arm, []

    def _open(self, width):
        self.opened_at.append(self.arm.at.position)
        return super()._open(width)

    def _close_jaws(self, force):
        return GripperReading(0.0014, False, 0.0)

    def _reading(self):
        return GripperReading(0.0014, False, 0.0)


def test_jaws_that_report_nothing_open_only_over_a_location(scripted):
    """At the recognition station, off every bin, the jaws are carried over the source and
    lowered into it before they open: what they may still pinch falls back into the tote,
    not out of the cell. Over a bin they open where they are."""
    task, cell, arm = tool_cell(scripted)
    jaws = JawsThatSeeNothing(arm)
    cell = Cell({"arm": arm, "suction": cell.suction, "jaws": jaws}, cell.locations, cell.recognition)
    cell.start()
    run_routine(use_tool(cell, "gripper", MotionSettings()))
    arm.at = Pose((0.6, 0.0, 0.5), arm.at.orientation)  # presenting to the recognition cameras
    run_routine(let_go_over_a_location(cell, "tote", MotionSettings()))
    x, y, z = jaws.opened_at[-1]
    assert over_location(cell, (x, y)) == "tote" and z < 0.1  # lowered onto the tote's floor, then opened
    arm.at = Pose((0.0, 0.5, 0.35), arm.at.orientation)  # over bin-a
    arm.log.clear()
    run_routine(let_go_over_a_location(cell, "tote", MotionSettings()))
    assert jaws.opened_at[-1] == (0.0, 0.5, 0.35) and arm.log == []  # opened in place
