"""One error hierarchy for every device, whatever its wire protocol.

Backends translate their libraries' errors (OSError, serial.SerialException,
can.CanError, RealSense RuntimeError, pybullet.error) into these, so the tree and the
recovery subtrees handle a fault by kind, not by library. Messages name the device
and what was being done: ``"arm 'arm': move_to: target outside workspace"``.
"""
from __future__ import annotations


class HalError(Exception):
    """Base of all device errors. `device` names the device, `operation` the call."""

    def __init__(self, device: str, operation: str, detail: str) -> None:
        self.device = device
        self.operation = operation
        self.detail = detail
        super().__init__(f"{device}: {operation}: {detail}")


class DeviceTimeout(HalError):
    """The device did not answer in time."""


class DeviceDisconnected(HalError):
    """The transport to the device is gone (socket closed, port vanished)."""


class ProtectiveStop(DeviceDisconnected):
    """The device stopped for a safety reason it reports or its driver infers: a collision,
    an emergency stop, a protective stop. The cell must not move again until a person has
    looked: the tree latches it and waits for an operator's acknowledgement."""


class MotionTimeout(ProtectiveStop, DeviceTimeout):
    """No reply to a motion within its timeout. A controller's emergency stop or motion
    supervision often halts the program with the socket left open: as far as the driver
    can tell it may be a protective stop, so it latches as one."""


class ProtocolError(HalError):
    """The device answered with bytes that do not parse as its protocol."""


class DeviceFault(HalError):
    """The device reports a fault of its own, or a reading is stale."""


class SafetyViolation(Exception):
    """A motion was refused before anything was sent: it would leave the safety envelope.

    Not a HalError: the device is fine, and reconnecting it would change nothing. The
    tree abandons what it was trying (a pick candidate, a place spot), counts the
    refusal apart from device faults, and never "recovers" from it (hal/safety.py)."""

    def __init__(self, device: str, operation: str, detail: str) -> None:
        self.device = device
        self.operation = operation
        self.detail = detail
        super().__init__(f"{device}: {operation}: {detail}")


class LifecycleError(HalError):
    """A call was made in a lifecycle state that does not allow it."""
