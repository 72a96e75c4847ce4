"""Recovery subtrees: what the cell does after a device fault, so a run never stalls.

    recover (selector)
    ├── device fault (sequence)
    │   ├── a device faulted?          the blackboard's `fault` record
    │   └── recover device             close + configure + activate with backoff;
    │                                  after the arm, the cup or the jaws, the arm goes
    │                                  home, and whatever the tool still holds is put
    │                                  back into the source bin (a tool that holds
    │                                  nothing lets go before it rises). A protective stop
    │                                  (a collision, an e-stop) latches first: the cell
    │                                  holds until an operator acknowledges it
    └── motion refused (sequence)
        ├── a motion was refused?      the blackboard's `refusal` record
        └── put down after refusal     nothing to reconnect: what the tool holds goes
                                       back into the source bin, the arm home

The stow tree runs this after a failed attempt. A recovered device makes the tick
RUNNING (the task goes on; the next tick retries the cycle); no fault, or a device
that stays down after every try, leaves the failure to the runner.
"""
from __future__ import annotations

import py_trees
from py_trees.common import Status

from hal.actions import Timer
from hal.errors import HalError, ProtectiveStop
from hal.interfaces import Arm, LifecycleState, ParallelGripper, SuctionCup
from trees.base import TaskBehaviour
from trees.checks import put_back_and_check, report_drop
from trees.tools import holding, let_go_over_a_location, rise_to_travel_height

BACKOFF_S = (0.05, 0.2, 0.8)  # waits before each reconnect attempt
LATCH_POLL_S = 0.5  # while latched, how often the tree looks for the acknowledgement


class DeviceFaulted(TaskBehaviour):
    """SUCCESS when a behaviour has reported a device fault this cycle."""

    READS = ("fault",)

    def step(self) -> Status:
        fault = self.read("fault")
        if fault is None:
            return Status.FAILURE
        self.feedback_message = f"{fault.device}: {fault.error} in {fault.operation}"
        return Status.SUCCESS


class RecoverDevice(TaskBehaviour):
    """Reconnect the faulted device with backoff; home the arm and put back what it holds."""

    READS = ("source_grams_before",)
    WRITES = ("fault",)

    def step(self):
        fault = self.read("fault")
        device = self.task.cell.devices.get(fault.device)
        if device is None:
            self.feedback_message = f"fault names no device of the cell: {fault.device}"
            self.bb.fault = None
            return Status.FAILURE
        latching = self.task.cell.arm.safety.protective_stop == "latch"
        if fault.protective and latching:
            yield from self._latch(fault.device, fault.operation, fault.detail)
        tries = 0
        last_error = ""
        for wait in BACKOFF_S:
            tries += 1
            yield Timer(wait, self.task.clock.now)  # RUNNING while it waits, on the run's clock
            try:
                if device.state is not LifecycleState.ACTIVE:
                    device.recover()
                if isinstance(device, (Arm, SuctionCup, ParallelGripper)):  # the tool may still hold something
                    arm = self.task.cell.arm
                    if arm.state is not LifecycleState.ACTIVE:  # it faulted too (putting back on an earlier try)
                        arm.recover()
                    yield from self._home_and_put_back(arm)
                break
            except ProtectiveStop as exc:  # it stopped for safety again while recovering: a person looks again
                last_error = str(exc)
                if latching:
                    yield from self._latch(exc.device, exc.operation, exc.detail)
            except HalError as exc:
                last_error = str(exc)
        else:
            self.task.emit("recovery", device=device.name, ok=False, tries=tries, error=last_error)
            self.feedback_message = f"{device.name} still down after {tries} tries: {last_error}"
            return Status.FAILURE
        self.bb.fault = None
        self.task.emit("recovery", device=device.name, ok=True, tries=tries, after=fault.error)
        self.feedback_message = f"{device.name} recovered after {tries} {'try' if tries == 1 else 'tries'}"
        return Status.SUCCESS

    def _latch(self, device: str, operation: str, detail: str):
        """Hold the cell, moving nothing, until an operator acknowledges (`pickfirst control
        RUN_DIR ack`) after this latch began; RUNNING meanwhile, so a stop or the budget can
        still end the task (the wind-down then moves nothing either). Each protective stop
        needs its own acknowledgement, one that happens during the recovery too."""
        self.task.latched = f"{device}: {detail}"
        seen = self.task.acks
        self.task.emit("latched", device=device, operation=operation, detail=detail)
        self.feedback_message = (f"latched: {device} stopped for safety; clear the cell, then "
                                 "`pickfirst control RUN_DIR ack` (an ABB controller then finishes the "
                                 "motion it was stopped in, when the arm reconnects)")
        try:
            while self.task.acks == seen:
                yield Timer(LATCH_POLL_S, self.task.clock.now)
        finally:
            if self.task.acks != seen:
                self.task.latched = None
        self.task.emit("acknowledged", device=device)

    def _home_and_put_back(self, arm: Arm):
        cell, motion = self.task.cell, self.task.motion
        held = holding(cell)
        if not held:
            # as a failed grasp does: let go where the tool is before it rises, so what the
            # fingers caught without the gripper seeing it stays there (a jaw timeout had
            # pinched a sponge that the reading missed, and the arm carried it home and out);
            # jaws away from every location go back over the source first
            yield from let_go_over_a_location(cell, self.source(), motion)
        yield from rise_to_travel_height(cell, motion)  # slowly out of the clutter first
        reason = f"{self.read('fault').device} fault"
        if holding(cell):  # still holding: back where it came from, then start over
            yield from put_back_and_check(self, reason, f"when put back after the {reason}")
        elif held:  # it slipped out on the way up (over a bin, it fell in there): the scales say where
            yield from report_drop(self, None, where=f"rising after the {reason}", name_by_weight=False)
        yield arm.start_home()


class MotionRefused(TaskBehaviour):
    """SUCCESS when the safety layer refused a motion this cycle."""

    READS = ("refusal",)

    def step(self) -> Status:
        refusal = self.read("refusal")
        if refusal is None:
            return Status.FAILURE
        self.feedback_message = f"{refusal.device}: {refusal.operation} refused: {refusal.detail}"
        return Status.SUCCESS


class PutDownAfterRefusal(TaskBehaviour):
    """A refused motion left the arm where it was: put back what the tool holds and go
    home. No device is reconnected, and no fault is counted: the envelope is working."""

    READS = ("source_grams_before",)
    WRITES = ("refusal",)

    def step(self):
        refusal, self.bb.refusal = self.read("refusal"), None
        cell, motion = self.task.cell, self.task.motion
        arm = cell.arm
        yield from rise_to_travel_height(cell, motion)
        if holding(cell):
            yield from put_back_and_check(self, f"{refusal.operation} refused",
                                          f"when put back after the refused {refusal.operation}")
        yield arm.start_home()
        self.feedback_message = f"after the refused {refusal.operation}: arm home, nothing held"
        return Status.SUCCESS


def create_recovery_tree() -> py_trees.behaviour.Behaviour:
    device = py_trees.composites.Sequence("device fault", memory=True, children=[
        DeviceFaulted("a device faulted?"),
        RecoverDevice("recover device"),
    ])
    refused = py_trees.composites.Sequence("motion refused", memory=True, children=[
        MotionRefused("a motion was refused?"),
        PutDownAfterRefusal("put down after refusal"),
    ])
    return py_trees.composites.Selector("recover", memory=False, children=[device, refused])
