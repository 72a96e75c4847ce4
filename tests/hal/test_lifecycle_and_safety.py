"""The HAL contract as every backend inherits it: lifecycle, faults, safety envelope."""
import pytest

from hal.errors import DeviceDisconnected, LifecycleError, SafetyViolation
from hal.interfaces import Arm, LifecycleState
from hal.safety import SafetyEnvelope, WorkspaceBox
from hal.types import GuardedMoveResult, Pose

ENVELOPE = SafetyEnvelope((WorkspaceBox("cell", (-1, -1, 0), (1, 1, 1)),), max_speed=0.5)


class RecordingArm(Arm):
    """A backend that records what reached it, to prove refused moves never do."""

    def __init__(self, fail_with=None):
        super().__init__("test-arm", ENVELOPE)
        self.sent = []
        self.at = Pose((0.0, 0.0, 0.5))
        self.fail_with = fail_with

    def _pose(self):
        return self.at

    def _joints(self):
        return (0.0,) * 6

    def _move_to(self, target, speed):
        if self.fail_with:
            raise self.fail_with
        self.sent.append(("move_to", target, speed))
        self.at = target
        return target

    def _guarded_move(self, target, speed):
        self.sent.append(("guarded_move", target, speed))
        return GuardedMoveResult(False, target, 0.0)

    def _home_pose(self):
        return Pose((0.0, 0.0, 0.5))


def active(arm):
    arm.configure()
    arm.activate()
    return arm


def test_lifecycle_order_is_enforced():
    arm = RecordingArm()
    assert arm.state is LifecycleState.UNCONFIGURED
    with pytest.raises(LifecycleError, match="expected active"):
        arm.move_to(Pose((0, 0, 0.5)))
    with pytest.raises(LifecycleError, match="expected inactive"):
        arm.activate()
    active(arm)
    assert arm.state is LifecycleState.ACTIVE and arm.health().ok
    arm.deactivate()
    assert arm.state is LifecycleState.INACTIVE
    arm.close()
    arm.close()  # idempotent
    assert arm.state is LifecycleState.CLOSED
    with pytest.raises(LifecycleError):
        arm.recover()


def test_outside_workspace_is_refused_before_sending():
    arm = active(RecordingArm())
    with pytest.raises(SafetyViolation, match=r"test-arm: move_to: target \(2.000, 0.000, 0.500\) m is outside"):
        arm.move_to(Pose((2.0, 0.0, 0.5)))
    with pytest.raises(SafetyViolation, match="outside"):
        arm.guarded_move(Pose((0.0, 0.0, -0.1)))
    assert arm.sent == []


def test_too_fast_or_bad_speed_is_refused():
    arm = active(RecordingArm())
    with pytest.raises(SafetyViolation, match="exceeds the limit 0.500"):
        arm.move_to(Pose((0.1, 0.0, 0.5)), speed=0.8)
    with pytest.raises(SafetyViolation, match="positive"):
        arm.move_to(Pose((0.1, 0.0, 0.5)), speed=0.0)
    with pytest.raises(SafetyViolation):
        arm.set_speed(5.0)
    with pytest.raises(SafetyViolation, match="not finite"):
        arm.move_to(Pose((float("nan"), 0.0, 0.5)))
    assert arm.sent == []
    arm.move_to(Pose((0.1, 0.0, 0.5)), speed=0.5)
    assert len(arm.sent) == 1


def test_device_error_puts_the_device_in_fault_and_recover_brings_it_back():
    arm = active(RecordingArm(fail_with=DeviceDisconnected("test-arm", "move_to", "socket closed")))
    with pytest.raises(DeviceDisconnected, match="test-arm: move_to: socket closed"):
        arm.move_to(Pose((0.1, 0.0, 0.5)))
    assert arm.state is LifecycleState.FAULT
    assert "socket closed" in arm.health().detail and not arm.health().ok
    arm.fail_with = None
    arm.recover()
    assert arm.state is LifecycleState.ACTIVE
    arm.move_to(Pose((0.1, 0.0, 0.5)))


def test_pose_normalises_and_rejects_non_quaternions():
    p = Pose.from_arrays((0, 0, 0), (0, 0, 0, 2))
    assert p.orientation == (0.0, 0.0, 0.0, 1.0)
    with pytest.raises(ValueError):
        Pose.from_arrays((0, 0, 0), (0, 0, 0, 0))


def test_a_stale_reading_is_a_fault():
    from hal.errors import DeviceFault
    from hal.interfaces import check_fresh

    check_fresh("scale", "reading", timestamp=10.0, now=10.05, max_age=0.1)
    with pytest.raises(DeviceFault, match=r"scale: reading: reading is 0.500 s old \(limit 0.100 s\)"):
        check_fresh("scale", "reading", timestamp=10.0, now=10.5, max_age=0.1)


def test_an_arm_that_cannot_say_where_it_is_sends_no_motion():
    # the path from an unknown start cannot be checked: the arm's error, and nothing sent
    from hal.errors import ProtocolError

    class Mute(RecordingArm):
        def _pose(self):
            raise ProtocolError("test-arm", "pose", "garbled reply")

    arm = active(Mute())
    with pytest.raises(ProtocolError, match="garbled reply"):
        arm.move_to(Pose((0.1, 0.0, 0.5)))
    assert arm.sent == []


def test_a_quaternion_that_is_not_one_is_refused():
    arm = active(RecordingArm())
    with pytest.raises(SafetyViolation, match=r"is not a unit quaternion \(norm 0.5000\)"):
        arm.move_to(Pose((0.1, 0.0, 0.5), (0.5, 0.0, 0.0, 0.0)))
    assert arm.sent == []
