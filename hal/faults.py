"""Fault injection: make a device fail on schedule, to rehearse recovery in sim.

A deployment lists faults as `[[faults]]` tables (device, operation, error, every /
at, times). `inject` wraps the device's two choke points (`Device._call` for calls,
`Device._begin` for actions) so the chosen operation raises the chosen HAL error
inside the device's own fault handling: the device goes to FAULT exactly as if the
hardware had failed, and stays there until `recover()`. An action (a motion, a
capture, a stroke) is started for real and fails on its first poll, while it runs, as
a socket that drops mid-motion. Nothing about the device's type changes, so the cell
and the tree treat it as any other.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from hal.actions import Action, FailedAction
from hal.errors import DeviceDisconnected, DeviceFault, DeviceTimeout, HalError, ProtectiveStop, ProtocolError
from hal.interfaces import Device

ERRORS: dict[str, type[HalError]] = {
    "timeout": DeviceTimeout,
    "disconnected": DeviceDisconnected,
    "fault": DeviceFault,
    "protocol": ProtocolError,
    "protective_stop": ProtectiveStop,  # a collision or an e-stop: the tree latches until acknowledged
}


@dataclass(frozen=True)
class FaultSpec:
    device: str
    operation: str  # a public operation: "capture", "move_to", "guarded_move", "reading", "on", ...
    error: str  # a key of ERRORS
    every: int = 0  # fail every N-th call of the operation (0: only the calls in `at`)
    at: tuple[int, ...] = ()  # fail these calls (1-based)
    times: int | None = None  # at most this many injected failures

    def __post_init__(self) -> None:
        if self.error not in ERRORS:
            raise ValueError(f"unknown fault error {self.error!r}; expected one of {', '.join(ERRORS)}")
        if self.every < 0 or any(n < 1 for n in self.at):
            raise ValueError("every must be >= 0 and at lists call numbers from 1")

    def fires(self, call: int, injected: int) -> bool:
        if self.times is not None and injected >= self.times:
            return False
        return call in self.at or (self.every > 0 and call % self.every == 0)


@dataclass
class FaultRecord:
    spec: FaultSpec
    calls: int = 0
    injected: int = 0
    log: list[int] = field(default_factory=list)  # call numbers that failed

    def next_call(self, device: str, operation: str) -> HalError | None:
        """Count a call of `operation`; the error to raise if this one is to fail."""
        if operation != self.spec.operation:
            return None
        self.calls += 1
        if not self.spec.fires(self.calls, self.injected):
            return None
        self.injected += 1
        self.log.append(self.calls)
        return ERRORS[self.spec.error](device, operation, f"injected {self.spec.error} (call {self.calls})")


def inject(device: Device, spec: FaultSpec) -> FaultRecord:
    """Make `device` fail as `spec` says; returns the live counters."""
    record = FaultRecord(spec)
    original: Callable[..., Any] = device._call

    def failing_call(operation: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        error = record.next_call(device.name, operation)
        if error is None:
            return original(operation, fn, *args, **kwargs)

        def fail(*_a: Any, **_k: Any) -> Any:
            raise error

        return original(operation, fail)

    original_begin: Callable[..., Action[Any]] = device._begin

    def failing_begin(operation: str, factory: Callable[..., Action[Any]], *args: Any) -> Action[Any]:
        action = original_begin(operation, factory, *args)
        error = record.next_call(device.name, operation)
        return action if error is None else FailedAction(device, action, error)

    device._call = failing_call  # type: ignore[method-assign]
    device._begin = failing_begin  # type: ignore[method-assign]
    return record
