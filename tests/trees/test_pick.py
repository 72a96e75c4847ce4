"""Pick behaviours against a scripted HAL: alternatives, feedback to the planner, lift check."""
import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from executive.config import PlannerConfig
from hal.cell import Cell
from hal.interfaces import ParallelGripper
from hal.types import GripperReading
from perception.types import GRASP_DOWN, SUCTION_DOWN, SUCTION_SIDE, GraspProposal, SuctionProposal
from trees.pick import SelectProposal, PickWithPrimitives, approach_axis, overshoot_above_floor
from ticking import run_to_end


def prop(x, y, score, primitive=SUCTION_DOWN, normal=(0.0, 0.0, 1.0), z=0.03):
    return SuctionProposal(np.array([x, y, z]), np.array(normal), primitive, score, (0, 0))


@pytest.fixture(autouse=True)
def fresh_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def run(behaviour, task, **bb):
    writer = py_trees.blackboard.Client(name="test")
    for key, value in bb.items():
        writer.register_key(key=f"/task/{key}", access=py_trees.common.Access.WRITE)
        writer.set(f"/task/{key}", value)
    behaviour.setup(task=task)
    return run_to_end(behaviour, task)[0]


def read(key):
    return py_trees.blackboard.Blackboard.get(f"/task/{key}")


def test_alternatives_are_tried_in_order_until_one_seals(scripted):
    task, events = scripted(good_spots=[(0.10, 0.0)])
    proposals = [prop(0.0, 0.0, 0.9), prop(0.10, 0.0, 0.8), prop(0.2, 0.0, 0.7)]
    assert run(SelectProposal(), task, proposals=proposals) is Status.SUCCESS
    status = run(PickWithPrimitives(), task)
    assert status is Status.SUCCESS
    pick = read("pick")
    assert np.allclose(pick.proposal.position, (0.10, 0.0, 0.03))
    attempts = [d for k, d in events if k == "attempt"]
    assert [(a["success"], a["reason"]) for a in attempts] == [(False, "no seal"), (True, "sealed")]
    history = task.planner.history
    assert [h.success for h in history] == [False, True]
    # the failed spot is now suppressed: the planner won't offer it again
    assert task.planner.suppressed(proposals[0]) and not task.planner.suppressed(proposals[2])
    # the first alternative's vacuum was switched off again before moving on
    assert task.cell.suction.calls == ["on", "off", "on"]
    # lifted: the safety layer now keeps the held object clear, 3 cm deep (it met the tool 3 cm above the floor)
    held = task.cell.arm.held_extent
    assert held is not None and held.max[2] == pytest.approx(0.03) and held.max[0] == pytest.approx(0.04)


def test_no_seal_anywhere_fails_with_each_reason(scripted):
    task, events = scripted(good_spots=[], surface_z=lambda x, y: None if x > 0.15 else 0.03)
    proposals = [prop(0.0, 0.0, 0.9), prop(0.2, 0.0, 0.8)]
    run(SelectProposal(), task, proposals=proposals)
    pick = PickWithPrimitives()
    assert run(pick, task) is Status.FAILURE
    assert "no seal" in pick.feedback_message and "no contact" in pick.feedback_message
    assert len(task.planner.history) == 2 and not any(h.success for h in task.planner.history)


def test_unsafe_approach_is_rejected_without_moving(scripted):
    task, events = scripted(good_spots=[(0.98, 0.0)])
    # a side spot at the workspace's edge: the pre-approach would leave the workspace box
    edge = prop(0.98, 0.0, 0.9, SUCTION_SIDE, normal=(1.0, 0.0, 0.0))
    run(SelectProposal(), task, proposals=[edge])
    pick = PickWithPrimitives()
    assert run(pick, task) is Status.FAILURE
    assert task.cell.arm.log == []
    assert task.planner.history == []  # no attempt of the primitive...
    assert task.planner.rejected[0].reason.startswith("unsafe")
    assert task.planner.suppressed(edge)  # ...but never offered again
    assert [k for k, _ in events if k in ("attempt", "rejected")] == ["rejected"]
    assert "refused" in pick.feedback_message


def test_guarded_approach_never_aims_into_the_bin_floor(scripted):
    task, _ = scripted(good_spots=[(0.0, 0.0)], surface_z=lambda x, y: 0.005)
    low = prop(0.0, 0.0, 0.9, z=0.005)  # a thin object: a 3 cm overshoot would aim 2.5 cm into the floor
    run(SelectProposal(), task, proposals=[low])
    assert run(PickWithPrimitives(), task) is Status.SUCCESS
    guarded = [pos for kind, pos in task.cell.arm.log if kind == "guarded_move"]
    descent, approach = guarded  # down to the pre-approach pose 8 cm above, then the approach
    assert descent[2] == pytest.approx(0.085) and approach[2] == pytest.approx(0.002)
    assert overshoot_above_floor(np.array([0, 0, 0.1]), np.array([0, 0, -1.0]), 0.03, 0.0) == 0.03
    assert overshoot_above_floor(np.array([0, 0, 0.1]), np.array([1.0, 0, 0]), 0.03, 0.0) == 0.03


def test_select_fails_when_everything_is_suppressed(scripted):
    task, _ = scripted()
    p = prop(0.0, 0.0, 0.9)
    task.planner.record(p, False, "no seal")
    sel = SelectProposal()
    assert run(sel, task, proposals=[p, prop(0.01, 0.0, 0.8)]) is Status.FAILURE
    assert "2 of 2 suppressed" in sel.feedback_message


def test_lift_fails_if_the_seal_is_lost(scripted):
    task, _ = scripted(good_spots=[(0.0, 0.0)])
    run(SelectProposal(), task, proposals=[prop(0.0, 0.0, 0.9)])
    task.cell.suction.drop_on_lift = True
    pick = PickWithPrimitives()
    assert run(pick, task) is Status.FAILURE
    assert pick.feedback_message.startswith("suction-down lost during lift")
    assert task.cell.suction.calls[-1] == "off"
    assert [a.success for a in task.planner.history] == [False]  # a pick that slips is a failed attempt


def test_suction_down_approaches_square_on_and_suction_side_at_a_fixed_tilt():
    side = prop(0.0, 0.0, 0.5, SUCTION_SIDE, normal=(1.0, 0.0, 0.0))
    tilt = np.radians(20.0)  # MotionSettings.side_tilt_deg
    assert np.allclose(approach_axis(side), (-np.cos(tilt), 0.0, -np.sin(tilt)))
    leaning = approach_axis(prop(0.0, 0.0, 0.5, SUCTION_SIDE, normal=(0.0, 0.6, 0.8)))
    assert np.allclose(leaning, (0.0, -np.cos(tilt), -np.sin(tilt)))  # from the side the face looks at
    tilted = approach_axis(prop(0, 0, 0.5, normal=(0.2, 0.0, 0.98)))
    assert np.allclose(tilted, -np.array([0.2, 0.0, 0.98]) / np.linalg.norm([0.2, 0.0, 0.98]))


def test_a_new_task_starts_with_a_clean_blackboard():
    from trees.base import clear_task_blackboard

    writer = py_trees.blackboard.Client(name="old run")
    writer.register_key(key="/task/source_empty", access=py_trees.common.Access.WRITE)
    writer.register_key(key="/other/keep", access=py_trees.common.Access.WRITE)
    writer.set("/task/source_empty", True)
    writer.set("/other/keep", 1)
    clear_task_blackboard()
    assert "/task/source_empty" not in py_trees.blackboard.Blackboard.storage
    assert py_trees.blackboard.Blackboard.get("/other/keep") == 1


# -- a batch rests on one capture -----------------------------------------------------
class ClosesOnNothing(ParallelGripper):
    """Jaws whose every grasp closes on nothing (the object was not where the capture saw it)."""

    def __init__(self):
        super().__init__("gripper")
        self.closes = 0

    def _full_opening(self):
        return 0.11

    def _open(self, width):
        return GripperReading(0.11 if width is None else width, False, 0.0)

    def _close_jaws(self, force):
        self.closes += 1
        return GripperReading(0.0, False, 0.0)

    def _reading(self):
        return GripperReading(0.0, False, 0.0)


def grasp(x, y, score):
    return GraspProposal(np.array([x, y, 0.05]), 0.0, 0.05, GRASP_DOWN, score, (0, 0), 0)


def test_alternatives_a_failed_grasp_may_have_disturbed_wait_for_a_new_capture(scripted):
    task, events = scripted(good_spots=[(0.05, 0.0), (0.2, 0.0)])
    cell = task.cell
    two_tools = type("TwoToolArm", (type(cell.arm),), {"_tools": lambda self: ("suction", "gripper")})
    arm = two_tools(lambda x, y: 0.03)
    jaws = ClosesOnNothing()
    suction = type(cell.suction)(arm, [(0.05, 0.0), (0.2, 0.0)])
    cell = Cell({"arm": arm, "suction": suction, "gripper": jaws}, cell.locations, cell.recognition)
    cell.start()
    task.cell = cell
    # a grasp that fails, a suction spot 5 cm from it (within reach of the fingers), one 20 cm away
    proposals = [grasp(0.0, 0.0, 0.9), prop(0.05, 0.0, 0.8), prop(0.2, 0.0, 0.7)]
    task.planner.config = PlannerConfig(grasp_gamma_early=1.0, alternative_spacing=0.03)
    run(SelectProposal(), task, proposals=proposals)
    assert [p.primitive for p in read("decision").alternatives] == [GRASP_DOWN, SUCTION_DOWN, SUCTION_DOWN]
    pick = PickWithPrimitives()
    assert run(pick, task) is Status.SUCCESS
    attempts = [(d["primitive"], d["reason"], d["position"][0]) for k, d in events if k == "attempt"]
    assert attempts == [(GRASP_DOWN, "closed on nothing", 0.0), (SUCTION_DOWN, "sealed", 0.2)]
    assert jaws.closes == 1
    # the one left for later is not suppressed: the next capture may offer it again
    assert not task.planner.suppressed(proposals[1])


def with_jaws(scripted):
    """A scripted task whose cell has a suction cup's arm and jaws that close on nothing."""
    task, _ = scripted()
    two_tools = type("TwoToolArm", (type(task.cell.arm),), {"_tools": lambda self: ("suction", "gripper")})
    task.cell = Cell({"arm": two_tools(), "gripper": ClosesOnNothing()}, task.cell.locations,
                     task.cell.recognition)
    task.cell.start()
    return task


def tote_heightmap(height: np.ndarray):
    """The 0.6 x 0.4 m tote at 2 mm cells, with these heights."""
    from perception.types import Bounds, Heightmap
    h = np.asarray(height, np.float32)
    return Heightmap(np.zeros((*h.shape, 3), np.uint8), h, h > 0, np.ones(h.shape, bool), np.zeros(h.shape, bool),
                     Bounds((-0.3, 0.3), (-0.2, 0.2), (0.0, 0.12)), 0.002)


def test_flush_grasps_the_slot_check_refused_come_back_only_when_nothing_else_is_left(scripted):
    from perception.types import FLUSH_GRASP
    from trees.perceive import DOUBTFUL_SCORE, ProposeGrasps

    task = with_jaws(scripted)
    h = np.zeros((200, 300), np.float32)
    h[80:110, 286:300] = 0.06  # leaning on the +x wall: no slot for the wall-side finger
    hm = tote_heightmap(h)
    elsewhere = prop(-0.2, 0.1, 0.5)
    behaviour = ProposeGrasps()
    assert run(behaviour, task, heightmap=hm, proposals=[elsewhere]) is Status.SUCCESS
    assert read("proposals") == [elsewhere]  # a suction spot is left: the doubtful grasps stay out
    task.planner.record(elsewhere, False, "no seal")  # ...now it has failed
    assert run(ProposeGrasps(), task, heightmap=hm, proposals=[elsewhere]) is Status.SUCCESS
    flush = [p for p in read("proposals") if p.primitive == FLUSH_GRASP]
    assert flush and all(p.position[0] > 0.25 for p in flush)
    assert max(p.score for p in flush) <= DOUBTFUL_SCORE


def test_grasps_the_jaws_cannot_open_wider_around_wait_until_nothing_else_is_left(scripted):
    """An object nearly as wide as the stroke (a bag of marbles against 11 cm jaws): the
    fingers have no room to land beside it and close on its top. Such grasps are tried
    only once everything else has failed."""
    from trees.perceive import DOUBTFUL_SCORE, ProposeGrasps

    task = with_jaws(scripted)
    h = np.zeros((200, 300), np.float32)
    h[60:140, 40:92] = 0.08  # 10.4 cm across x, 16 cm along y: fits only the 11 cm opening, the full stroke
    h[60:140, 200:225] = 0.06  # 5 cm across: fits 7 cm, with room to spare
    hm = tote_heightmap(h)
    assert run(ProposeGrasps(), task, heightmap=hm, proposals=[]) is Status.SUCCESS
    first = [p for p in read("proposals") if p.primitive == GRASP_DOWN]
    assert first and all(p.position[0] > 0.05 for p in first)  # the narrow box only
    assert all(p.width + task.motion.grasp_margin <= 0.11 + 1e-6 for p in first)
    for p in first:
        task.planner.record(p, False, "closed on nothing")
    assert run(ProposeGrasps(), task, heightmap=hm, proposals=[]) is Status.SUCCESS
    wide = [p for p in read("proposals") if p.primitive == GRASP_DOWN and not task.planner.suppressed(p)]
    assert wide and all(p.position[0] < -0.1 for p in wide)  # now the wide one, as a last resort
    assert max(p.score for p in wide) <= DOUBTFUL_SCORE


@pytest.mark.parametrize("tote_now, dropped", [(1000.0, False), (800.0, True)])
def test_an_object_lost_during_the_lift_that_did_not_fall_back_is_a_drop(scripted, tote_now, dropped):
    """Back in the tote (its scale at the reading before the pick): a failed attempt, nothing
    more. 200 g short: it went over the wall, and the tracker's tote loses it."""
    from executive.state import StateTracker
    task, events = scripted(good_spots=[(0.0, 0.0)], tote_grams=tote_now)
    task.state = StateTracker.for_locations(task.cell.locations, {"tote": ["unknown", "unknown"]}, {"cup": 0.2})
    task.masses = {"cup": 0.2}
    run(SelectProposal(), task, proposals=[prop(0.0, 0.0, 0.9)], source_grams_before=1000.0)
    task.cell.suction.drop_on_lift = True
    assert run(PickWithPrimitives(), task) is Status.FAILURE
    drops = [data for kind, data in events if kind == "dropped"]
    if dropped:
        assert drops == [{"back_in_source": False, "name": "cup", "where": "during the lift"}]
        assert task.state.snapshot()["tote"] == ["unknown"]
    else:
        assert drops == [] and task.state.snapshot()["tote"] == ["unknown", "unknown"]
