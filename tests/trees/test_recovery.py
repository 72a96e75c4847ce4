"""Recovery subtrees against a scripted HAL with injected faults."""
import py_trees
import pytest
from py_trees.common import Status

from hal.errors import DeviceDisconnected
from hal.faults import FaultSpec, inject
from hal.interfaces import LifecycleState
from hal.types import Pose
from trees.base import TaskBehaviour
from trees.recovery import BACKOFF_S, create_recovery_tree
from ticking import run_to_end


@pytest.fixture(autouse=True)
def fresh_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


class MoveArm(TaskBehaviour):
    def step(self):
        self.task.cell.arm.move_to(Pose((0.1, 0.0, 0.3), (1.0, 0.0, 0.0, 0.0)))
        return Status.SUCCESS


def tick(root, task):
    tree = py_trees.trees.BehaviourTree(root)
    tree.setup(task=task)
    return run_to_end(tree, task)[0]


def test_arm_fault_is_recovered_homed_and_the_held_object_put_back(scripted):
    task, events = scripted(good_spots=[(0.6, 0.0)])
    arm, suction = task.cell.arm, task.cell.suction
    suction.on()  # holding something at home
    inject(arm, FaultSpec("arm", "move_to", "fault", at=(1,)))
    root = py_trees.composites.Selector("root", memory=True, children=[MoveArm("move"), create_recovery_tree()])
    assert tick(root, task) is Status.SUCCESS  # the move failed, the recovery succeeded
    assert arm.state is LifecycleState.ACTIVE
    assert [k for k, _ in events] == ["fault", "put_back", "recovery"]
    fault = events[0][1]
    assert fault["device"] == "arm" and fault["error"] == "DeviceFault"
    assert events[2][1]["ok"] and events[2][1]["tries"] == 1
    assert arm.at.position == (0.6, 0.0, 0.55)  # home
    moves = [pos for kind, pos in arm.log if kind == "move_to"]
    assert (0.0, 0.0, 0.35) in moves  # over the source's centre, where the object was let go
    assert suction.calls[-1] == "off"
    assert task.clock.now() >= BACKOFF_S[0]  # it waited before reconnecting, on the task clock
    assert py_trees.blackboard.Blackboard.get("/task/fault") is None


def test_a_device_that_stays_down_fails_after_backoff(scripted):
    task, events = scripted()
    suction = task.cell.suction
    suction._state = LifecycleState.FAULT

    def refuse():
        raise DeviceDisconnected("suction", "configure", "no answer")

    suction._on_configure = refuse
    writer = py_trees.blackboard.Client(name="test")
    writer.register_key(key="/task/fault", access=py_trees.common.Access.WRITE)
    from trees.base import DeviceFaultRecord
    writer.set("/task/fault", DeviceFaultRecord("suction", "on", "DeviceDisconnected", "gone", "pick"))
    assert tick(create_recovery_tree(), task) is Status.FAILURE
    assert list(BACKOFF_S) == sorted(BACKOFF_S) and task.clock.now() >= sum(BACKOFF_S)  # growing backoff, all waited
    assert events[-1][0] == "recovery" and not events[-1][1]["ok"] and events[-1][1]["tries"] == 3


def test_no_fault_means_nothing_to_recover(scripted):
    task, events = scripted()
    assert tick(create_recovery_tree(), task) is Status.FAILURE
    assert events == []


class SuckHere(TaskBehaviour):
    def step(self):
        yield self.task.cell.suction.start_on()
        return Status.SUCCESS


def test_a_suction_fault_while_the_vacuum_builds_up_puts_back_what_the_cup_caught(scripted):
    task, events = scripted(good_spots=[(0.6, 0.0)])
    suction = task.cell.suction
    inject(suction, FaultSpec("suction", "on", "protocol", at=(1,)))  # fails mid-action: the cup has sealed
    root = py_trees.composites.Selector("root", memory=True, children=[SuckHere("suck"), create_recovery_tree()])
    assert tick(root, task) is Status.SUCCESS
    kinds = [k for k, _ in events]
    assert kinds == ["fault", "put_back", "recovery"], kinds
    assert events[1][1]["reason"] == "suction fault" and suction.calls[-1] == "off"
    assert suction.state is LifecycleState.ACTIVE


def test_a_protective_stop_while_recovering_latches_again_one_ack_moves_once(scripted):
    # a collision, an ack; the recovery's first motion collides again: a second latch, a second ack
    task, events = scripted(good_spots=[(0.6, 0.0)])
    arm = task.cell.arm
    inject(arm, FaultSpec("arm", "move_to", "protective_stop", at=(1, 2)))
    root = py_trees.composites.Selector("root", memory=True, children=[MoveArm("move"), create_recovery_tree()])
    tree = py_trees.trees.BehaviourTree(root)
    tree.setup(task=task)

    def tick_until(kind, count, limit=400):
        for _ in range(limit):
            tree.tick()
            task.clock.advance(task.tick_s)
            if sum(k == kind for k, _ in events) >= count:
                return
        raise AssertionError(f"no {count} x {kind}: {[k for k, _ in events]}")

    tick_until("latched", 1)
    moves = len(arm.log)
    for _ in range(20):  # latched: nothing moves, however long it waits
        tree.tick()
        task.clock.advance(task.tick_s)
    assert len(arm.log) == moves and task.latched
    task.acks += 1
    tick_until("latched", 2)  # the recovery's move collided: latched again, not retried
    assert [k for k, _ in events].count("acknowledged") == 1
    task.acks += 1
    for _ in range(400):
        tree.tick()
        task.clock.advance(task.tick_s)
        if root.status is not Status.RUNNING:
            break
    assert root.status is Status.SUCCESS
    assert [k for k, _ in events if k in ("fault", "latched", "acknowledged", "recovery")] == \
        ["fault", "latched", "acknowledged", "latched", "acknowledged", "recovery"]
    assert task.latched is None and arm.state is LifecycleState.ACTIVE


@pytest.mark.parametrize("tote_now, dropped", [(1000.0, False), (800.0, True)])
def test_an_object_put_back_after_a_fault_that_the_source_scale_misses_is_a_drop(scripted, tote_now, dropped):
    """Put back over the tote after an arm fault: the tote's scale at its reading before the
    pick is the end of it; 200 g short, the object went elsewhere and the tracker is told."""
    from executive.state import StateTracker
    task, events = scripted(good_spots=[(0.6, 0.0)], tote_grams=tote_now)
    task.masses = {"cup": 0.2}
    task.state = StateTracker.for_locations(task.cell.locations, {"tote": ["unknown", "unknown"]}, task.masses)
    writer = py_trees.blackboard.Client(name="test")
    writer.register_key(key="/task/source_grams_before", access=py_trees.common.Access.WRITE)
    writer.set("/task/source_grams_before", 1000.0)
    task.cell.suction.on()
    inject(task.cell.arm, FaultSpec("arm", "move_to", "fault", at=(1,)))
    root = py_trees.composites.Selector("root", memory=True, children=[MoveArm("move"), create_recovery_tree()])
    assert tick(root, task) is Status.SUCCESS
    drops = [data for kind, data in events if kind == "dropped"]
    if dropped:
        assert drops == [{"back_in_source": False, "name": "cup", "where": "when put back after the arm fault"}]
        assert task.state.snapshot()["tote"] == ["unknown"]
    else:
        assert drops == [] and task.state.snapshot()["tote"] == ["unknown", "unknown"]


class DescendInTote(TaskBehaviour):
    def step(self):
        self.task.cell.arm.move_to(Pose((0.1, 0.0, 0.05), (1.0, 0.0, 0.0, 0.0)))
        return Status.SUCCESS


def test_a_tool_that_holds_nothing_after_a_fault_lets_go_before_it_rises(scripted):
    # what the fingers or the cup caught without the device seeing it stays in the bin
    task, events = scripted()
    arm, suction = task.cell.arm, task.cell.suction
    suction.on()  # no seal here
    heights = []
    record = suction._set
    suction._set = lambda on: (heights.append((on, arm.at.position[2])), record(on))[1]
    inject(arm, FaultSpec("arm", "move_to", "fault", at=(1,)))  # faults with the cup down in the tote
    root = py_trees.composites.Selector("root", memory=True, children=[DescendInTote("down"), create_recovery_tree()])
    assert tick(root, task) is Status.SUCCESS
    assert heights and heights[0] == (False, 0.05)  # off where the cup was, before any rise
    assert [k for k, _ in events] == ["fault", "recovery"]  # nothing held: nothing put back
    assert arm.at.position == (0.6, 0.0, 0.55)


def test_an_object_that_slips_out_while_the_recovery_rises_is_a_drop(scripted):
    """An arm fault during a place's descent; rising from it, the object slipped out (on
    fault-mix seed 9606 into the bin below, while the tracker kept it in the tote). The
    tote's scale is 66 g short of its reading before the pick: the object left it."""
    from executive.state import StateTracker
    task, events = scripted(good_spots=[(0.1, 0.0)], tote_grams=934.0)
    task.masses = {"sponges": 0.066}
    task.state = StateTracker.for_locations(task.cell.locations, {"tote": ["unknown", "unknown"]}, task.masses)
    writer = py_trees.blackboard.Client(name="test")
    writer.register_key(key="/task/source_grams_before", access=py_trees.common.Access.WRITE)
    writer.set("/task/source_grams_before", 1000.0)
    arm, suction = task.cell.arm, task.cell.suction
    arm.move_to(Pose((0.1, 0.0, 0.05), (1.0, 0.0, 0.0, 0.0)))
    suction.on()
    suction.drop_on_lift = True  # lost above 0.2 m
    inject(arm, FaultSpec("arm", "move_to", "fault", at=(1,)))
    root = py_trees.composites.Selector("root", memory=True, children=[DescendInTote("down"), create_recovery_tree()])
    assert tick(root, task) is Status.SUCCESS
    drops = [data for kind, data in events if kind == "dropped"]
    assert drops == [{"back_in_source": False, "name": None, "where": "rising after the arm fault"}]
    assert task.state.snapshot()["tote"] == ["unknown"]


def test_the_recovery_backs_out_of_the_clutter_slowly_before_it_rises(scripted):
    """An arm fault with the cup down in the tote, holding: the recovery backs the cup out
    along its axis at the approach speed, then rises at the arm's speed (on fault-mix seed
    10202 a full-speed rise from the pile, the socks on the cup, flung a wine glass out of
    the tote)."""
    task, events = scripted(good_spots=[(0.1, 0.0)])
    arm, suction = task.cell.arm, task.cell.suction
    arm.move_to(Pose((0.1, 0.0, 0.05), (1.0, 0.0, 0.0, 0.0)))
    suction.on()
    inject(arm, FaultSpec("arm", "move_to", "fault", at=(1,)))
    first = len(arm.log)
    root = py_trees.composites.Selector("root", memory=True, children=[DescendInTote("down"), create_recovery_tree()])
    assert tick(root, task) is Status.SUCCESS
    moves = [(pos, speed) for (kind, pos), speed in zip(arm.log[first:], arm.move_speeds[first:])
             if kind == "move_to"]
    assert moves[0][0] == (0.1, 0.0, 0.05)  # the descent, which faulted there
    motion = task.motion
    (back, back_speed), (up, up_speed) = moves[1], moves[2]
    assert back == pytest.approx((0.1, 0.0, 0.05 + motion.approach_distance))  # straight back up the cup's axis
    assert back_speed == motion.approach_speed
    assert up == pytest.approx((0.1, 0.0, motion.safe_z)) and (up_speed or 1.0) > back_speed
    assert "put_back" in [k for k, _ in events]
