"""Actions: started, polled, stopped; the blocking calls are their thin helpers."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from executive.cell_builder import build_cell
from executive.config import DEFAULT_DEPLOYMENT, load_deployment
from hal.actions import ActionState, ActionStopped, PolledAction, ThreadAction, Timer
from hal.errors import DeviceTimeout
from hal.faults import FaultSpec, inject
from hal.interfaces import Device, LifecycleState
from hal.types import Pose

DOWN = (1.0, 0.0, 0.0, 0.0)


class Box(Device):
    role = "box"


def started(device: Device) -> Device:
    device.configure()
    device.activate()
    return device


def counting(n: int, log: list):
    for i in range(n):
        log.append(i)
        yield 0.0
    return "done"


def test_a_polled_action_runs_one_slice_per_poll_and_returns_its_value():
    box, log = started(Box("box")), []
    action = PolledAction(box, "count", counting(3, log))
    assert action.poll() is ActionState.RUNNING and log == [0]
    action.poll(), action.poll()
    assert action.poll() is ActionState.SUCCEEDED and action.value() == "done" and log == [0, 1, 2]


def test_a_stopped_action_closes_its_routine_and_says_so():
    box, cleaned = started(Box("box")), []

    def routine():
        try:
            while True:
                yield 0.0
        finally:
            cleaned.append(True)

    action = PolledAction(box, "spin", routine())
    action.poll()
    action.stop()
    assert action.state is ActionState.STOPPED and cleaned == [True]
    with pytest.raises(ActionStopped):
        action.value()
    action.stop()  # a second stop changes nothing
    assert action.state is ActionState.STOPPED


def test_a_failing_slice_fails_the_action_and_faults_the_device():
    box = started(Box("box"))

    def routine():
        yield 0.0
        raise DeviceTimeout("box", "count", "no answer")

    action = PolledAction(box, "count", routine())
    action.poll()
    assert action.poll() is ActionState.FAILED and isinstance(action.error, DeviceTimeout)
    assert box.state is LifecycleState.FAULT
    with pytest.raises(DeviceTimeout):
        action.wait()


def test_wait_sleeps_as_the_routine_asks_and_poll_never_does():
    box, sleeps = started(Box("box")), []
    now = [0.0]

    def routine():
        yield 0.5
        yield 0.25
        return 7

    action = PolledAction(box, "slow", routine(), clock=lambda: now[0], sleep=lambda s: (sleeps.append(s),
                                                                                         now.__setitem__(0, now[0] + s)))
    action.poll()  # the first slice asks for 0.5 s
    action.poll()  # not due: nothing runs
    assert action.running and sleeps == []
    assert action.wait() == 7 and sleeps == [0.5, 0.25]


def test_a_thread_action_runs_off_the_caller_thread_and_stop_uses_the_stop_function():
    box = started(Box("box"))
    release = threading.Event()
    action = ThreadAction(box, "move", lambda: release.wait(5.0) and "arrived", stop_fn=release.set)
    time.sleep(0.05)
    assert action.poll() is ActionState.RUNNING
    action.stop()
    assert action.state is ActionState.STOPPED


def test_a_timer_waits_on_the_clock_it_is_given():
    now = [10.0]
    timer = Timer(0.2, lambda: now[0])
    assert timer.poll() is ActionState.RUNNING
    now[0] = 10.2
    assert timer.poll() is ActionState.SUCCEEDED


@pytest.fixture
def sim_cell():
    cell = build_cell(load_deployment(DEFAULT_DEPLOYMENT), {"objects": 0, "seed": 1, "object_set": "blobs",
                                                             "camera_noise": False})
    cell.start()
    yield cell
    cell.close()


def test_a_sim_motion_moves_one_tick_per_poll_and_stops_where_it_is(sim_cell):
    arm, truth = sim_cell.arm, sim_cell.ground_truth
    arm.set_speed(0.5)
    start, t0 = np.array(arm.pose().position), truth.sim_time()
    action = arm.start_move_to(Pose((0.0, 0.0, 0.55), DOWN))  # 0.6 m at 0.5 m/s
    assert truth.sim_time() == t0  # starting moves nothing: the poll does
    for _ in range(10):
        assert action.poll(0.05) is ActionState.RUNNING
    assert truth.sim_time() - t0 == pytest.approx(0.5, abs=1e-6)  # ten ticks of 0.05 s
    action.stop()
    here = np.array(arm.pose().position)
    assert action.state is ActionState.STOPPED
    assert 0.05 < start[0] - here[0] < 0.55  # part way
    truth.let_time_pass(0.5)
    assert np.allclose(arm.pose().position, here)  # a stopped tool stays put
    assert arm.move_to(Pose((0.0, 0.0, 0.55), DOWN)).position == pytest.approx((0.0, 0.0, 0.55), abs=1e-6)


def test_an_injected_fault_fails_an_action_while_it_runs(sim_cell):
    arm = sim_cell.arm
    inject(arm, FaultSpec("arm", "move_to", "disconnected", at=(1,)))
    before = np.array(arm.pose().position)
    action = arm.start_move_to(Pose((0.0, 0.0, 0.55), DOWN))
    assert action.poll(0.05) is ActionState.FAILED
    assert arm.state is LifecycleState.FAULT and type(action.error).__name__ == "DeviceDisconnected"
    moved = np.linalg.norm(np.array(arm.world.tool_pose()[0]) - before)
    assert 0.0 < moved < 0.1  # it had started: the fault came mid-motion
