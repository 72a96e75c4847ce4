"""The four primitives in the pybullet cell: each picks what it is for, physically.

A scripted scene per primitive (one object where the primitive matters), then the
tree's own perceive / propose / select / pick behaviours, as in a stow attempt, until
the object is held at travel height or the tries run out.
"""
from __future__ import annotations

import numpy as np
import pytest
from py_trees.common import Status

from executive.cell_builder import build_cell
from executive.clock import SourceClock
from executive.config import DEFAULT_DEPLOYMENT, PlannerConfig, load_deployment
from executive.planner import Planner
from sim.objects import ObjectSpec, data_path
from sim.pb import p
from trees.base import clear_task_blackboard
from trees.context import TaskContext
from trees.perceive import CaptureSource, ProposeGrasps, ProposeSuction
from trees.pick import PickWithPrimitives, SelectProposal
from ticking import run_to_end

WALL_X = 0.3  # the tote's +x inner wall


def jenga(porous: bool = False) -> ObjectSpec:
    """A 15 x 5 x 3 cm wooden block."""
    return ObjectSpec("jenga", data_path("jenga", "jenga.urdf"), 0.08, (0.9, 0.5, 0.1), porous=porous)


def quat_from_axes(ex, ey, ez):
    R = np.stack([ex, ey, ez], axis=1)
    w = np.sqrt(max(0.0, 1 + np.trace(R))) / 2
    return [(R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w), w]


@pytest.fixture
def cell_with():
    """The sim cell with the tote emptied and one scripted object in it."""
    cells = []

    def make(spec: ObjectSpec, position, orientation, camera_noise: bool = False):
        cell = build_cell(load_deployment(DEFAULT_DEPLOYMENT), {"objects": 0, "seed": 1, "object_set": "blobs",
                                                                "camera_noise": camera_noise})
        cells.append(cell)
        world = cell.arm.world if hasattr(cell.arm, "world") else None
        cell.start()
        world = cell.arm.world
        world.add_object(spec, position, orientation, settle_steps=600)
        return cell, world

    yield make
    for c in cells:
        c.close()


def attempt_until_held(cell, tries: int = 6) -> tuple[Planner, list]:
    """Perceive, propose, select and pick as the stow attempt does, until something is held."""
    clear_task_blackboard()
    clock = SourceClock(cell.ground_truth.sim_time)
    planner = Planner(PlannerConfig(alternatives=1), clock)
    task = TaskContext(cell=cell, planner=planner, clock=clock, budget_s=600.0, started_at=clock.now())
    steps = [CaptureSource(), ProposeSuction(), ProposeGrasps(), SelectProposal(), PickWithPrimitives()]
    for b in steps:
        b.setup(task=task)
    proposals_seen = []
    for _ in range(tries):
        for b in steps:
            run_to_end(b, task)
            if isinstance(b, ProposeGrasps):
                proposals_seen.append(list(b.bb.proposals))
            if b.status is not Status.SUCCESS:
                break
        else:
            break
    return planner, proposals_seen


def test_flush_grasp_picks_a_block_by_the_wall_that_suction_and_grasp_down_cannot(cell_with):
    # porous (no seal), lying 1.5 cm off the wall: too close for the baseline's 3.6 cm fingers beside
    # it, room for the sim's 1.2 cm finger slid down along the wall
    x = WALL_X - 0.015 - 0.025
    cell, world = cell_with(jenga(porous=True), (x, 0.0, 0.016), p.getQuaternionFromEuler([0, 0, np.pi / 2]))
    planner, proposals = attempt_until_held(cell)
    outcomes = [(a.primitive, a.success) for a in planner.history]
    assert outcomes[-1] == ("flush-grasp", True), outcomes
    assert world.held_object() == "jenga" and world.position("jenga")[2] > 0.2
    assert not any(ok for prim, ok in outcomes if prim in ("suction-down", "grasp-down"))
    on_block = [q for q in proposals[0] if q.primitive == "grasp-down" and abs(q.position[0] - x) < 0.03]
    assert on_block == []  # the baseline sees no room for a down grasp beside the wall


def test_suction_side_picks_a_block_leaning_on_the_wall(cell_with):
    a = np.radians(50.0)  # the block's 5 cm side rises towards the wall
    ex, ey = np.array([0.0, 1.0, 0.0]), np.array([np.cos(a), 0.0, np.sin(a)])
    centre = (WALL_X - 0.002 - (0.025 * np.cos(a) + 0.015 * np.sin(a)), 0.0,
              0.025 * np.sin(a) + 0.015 * np.cos(a) + 0.002)
    cell, world = cell_with(jenga(), centre, quat_from_axes(ex, ey, np.cross(ex, ey)))
    normal = np.array(p.getMatrixFromQuaternion(p.getBasePositionAndOrientation(
        world.body_of("jenga"), physicsClientId=world.client)[1])).reshape(3, 3)[:, 2]
    assert 40.0 < np.degrees(np.arccos(abs(normal[2]))) < 60.0  # still leaning: its face is no suction-down surface
    planner, _ = attempt_until_held(cell)
    outcomes = [(a.primitive, a.success) for a in planner.history]
    assert outcomes[-1] == ("suction-side", True), outcomes
    assert world.held_object() == "jenga"


def test_grasp_down_lifts_a_porous_block_in_the_open(cell_with):
    cell, world = cell_with(jenga(porous=True), (0.0, 0.0, 0.016), p.getQuaternionFromEuler([0, 0, 0.3]))
    planner, _ = attempt_until_held(cell)
    outcomes = [(a.primitive, a.success) for a in planner.history]
    assert outcomes[-1] == ("grasp-down", True), outcomes
    assert cell.gripper.reading().width == pytest.approx(0.05, abs=0.006)  # across the 5 cm side
    assert world.held_object() == "jenga" and world.position("jenga")[2] > 0.2


def test_suction_down_seals_on_a_flat_top(cell_with):
    cell, world = cell_with(jenga(), (0.0, 0.0, 0.016), p.getQuaternionFromEuler([0, 0, 0.3]))
    planner, _ = attempt_until_held(cell)
    assert (planner.history[-1].primitive, planner.history[-1].success) == ("suction-down", True)
    assert cell.suction.reading().sealed and world.held_object() == "jenga"


@pytest.mark.parametrize("mass, tracked, empty", [(0.012, [], True), (0.012, ["unknown"], False), (0.08, [], False)])
def test_a_source_its_scale_and_the_tracker_call_empty_is_empty_whatever_the_cameras_see(cell_with, mass, tracked,
                                                                                         empty):
    """What the cameras see in a tote whose scale reads no more than policy.back_in_source_g
    (20 g) and where the tracker lists nothing is no object to pick (shadows and wall edges
    once kept an emptied tote busy): a 12 g block is left; listed, or at 80 g, it is not."""
    from executive.state import StateTracker

    block = ObjectSpec("jenga", data_path("jenga", "jenga.urdf"), mass, (0.9, 0.5, 0.1))
    cell, world = cell_with(block, (0.0, 0.0, 0.016), p.getQuaternionFromEuler([0, 0, 0.3]))
    clear_task_blackboard()
    clock = SourceClock(cell.ground_truth.sim_time)
    task = TaskContext(cell=cell, planner=Planner(PlannerConfig(), clock), clock=clock, budget_s=600.0,
                       started_at=clock.now())
    task.state = StateTracker.for_locations(cell.locations, {"tote": tracked})
    capture, propose = CaptureSource(), ProposeSuction()
    for b in (capture, propose):
        b.setup(task=task)
        run_to_end(b, task)
    assert propose.bb.source_empty is empty
    assert (propose.status is Status.FAILURE) is empty


def test_a_clear_glass_the_depth_cameras_barely_see_is_found_and_picked(cell_with):
    """The depth cameras return (almost) no depth on the clear wine glass; once few objects
    are left, the heightmap is fused again with the dropouts over the floor filled at 3 cm
    (the paper's rule for missing depth), so the glass gets grasps and is picked instead of
    the source being called empty with it still there."""
    from sim.arc_items import item_spec, read_items

    glass = item_spec(read_items().get("plastic_wine_glass"))
    cell, world = cell_with(glass, (0.0, 0.0, 0.05), p.getQuaternionFromEuler([np.pi / 2, 0, 0.4]), camera_noise=True)
    where = world.position("plastic_wine_glass")
    planner, proposals = attempt_until_held(cell)
    assert proposals and any(q.primitive == "grasp-down" and np.hypot(*(np.asarray(q.position[:2]) - where[:2])) < 0.06
                             for q in proposals[0])
    assert world.held_object() == "plastic_wine_glass", [(a.primitive, a.success) for a in planner.history]
