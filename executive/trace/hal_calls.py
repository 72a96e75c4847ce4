"""Record every HAL call of a run: thin proxies around a cell's devices.

`traced_cell(cell, sink)` returns a copy of the cell whose devices are `TracedDevice`
proxies: each public method call is passed through to the real device, timed, and
reported to `sink(device, role, operation, args, kwargs, duration_s, result, error)`,
whether it returns or raises (the exception is re-raised unchanged). An action
(`start_move_to`, ...) is reported when it is done, under its operation's name
(`move_to`), with the time from its start, its result or error, and how it ended
(`succeeded`, `failed`, `stopped`). Attributes that
are not methods (`name`, `state`, `safety`, ...) are the device's own. A proxy passes
`isinstance` checks for the device's class, so `Cell.arm`, `Cell.suction`, ... find
them. Calls a device makes on itself (`Arm.home` moving with `move_to`) are not
recorded twice: only the call made through the proxy is.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable

from hal.actions import Action, ActionState

Sink = Callable[..., None]

#: Roles whose calls are not recorded: the simulator's ground truth only scores a run.
UNTRACED_ROLES = frozenset({"ground_truth"})


class TracedDevice:
    """Proxy of one device; `isinstance(proxy, type(device))` holds."""

    __slots__ = ("_device", "_sink", "_methods")

    def __init__(self, device: Any, sink: Sink) -> None:
        object.__setattr__(self, "_device", device)
        object.__setattr__(self, "_sink", sink)
        object.__setattr__(self, "_methods", {})

    @property  # type: ignore[misc]
    def __class__(self):  # isinstance() consults __class__ when type() does not match
        return type(object.__getattribute__(self, "_device"))

    @property
    def wrapped(self) -> Any:
        return object.__getattribute__(self, "_device")

    def __getattr__(self, name: str) -> Any:
        device = object.__getattribute__(self, "_device")
        attr = getattr(device, name)
        if name.startswith("_") or not callable(attr) or not hasattr(attr, "__self__"):
            return attr
        methods = object.__getattribute__(self, "_methods")
        wrapper = methods.get(name)
        if wrapper is None:
            wrapper = methods[name] = _recording(device, name, attr, object.__getattribute__(self, "_sink"))
        return wrapper

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(object.__getattribute__(self, "_device"), name, value)

    def __repr__(self) -> str:
        return f"TracedDevice({object.__getattribute__(self, '_device')!r})"


def _recording(device: Any, operation: str, method: Callable[..., Any], sink: Sink) -> Callable[..., Any]:
    name, role = getattr(device, "name", "?"), getattr(device, "role", "?")
    now = time.perf_counter
    # an action (`start_move_to`) is recorded once it is done, as the operation it runs
    recorded = operation[len("start_"):] if operation.startswith("start_") else operation

    def call(*args: Any, **kwargs: Any) -> Any:
        t0 = now()
        try:
            result = method(*args, **kwargs)
        except Exception as exc:
            _report(sink, name, role, recorded, args, kwargs, now() - t0, None, exc)
            raise
        if isinstance(result, Action):
            def done(action: Action) -> None:
                _report(sink, name, role, recorded, args, kwargs, now() - t0,
                        action.result, action.error if action.state is not ActionState.SUCCEEDED else None,
                        action.state.value)
            result.add_done_callback(done)
            return result
        _report(sink, name, role, operation, args, kwargs, now() - t0, result, None)
        return result

    call.__name__ = operation
    call.__doc__ = getattr(method, "__doc__", None)
    return call


def _report(sink: Sink, *fields: Any) -> None:
    try:
        sink(*fields)
    except Exception:  # recording must never change what the cell does
        pass


def traced_cell(cell: Any, sink: Sink) -> Any:
    """A copy of `cell` (a `hal.cell.Cell`) with every device but the untraced roles proxied."""
    devices = {name: dev if getattr(dev, "role", None) in UNTRACED_ROLES else TracedDevice(dev, sink)
               for name, dev in cell.devices.items()}
    return dataclasses.replace(cell, devices=devices)
