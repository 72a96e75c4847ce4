"""Injected faults behave as real device faults: FAULT state until recover()."""
import pytest

from hal.errors import DeviceDisconnected, DeviceTimeout, LifecycleError
from hal.faults import FaultSpec, inject
from hal.interfaces import LifecycleState, Scale
from hal.types import ScaleReading


class CountingScale(Scale):
    def __init__(self):
        super().__init__("scale")
        self.reads = 0

    def _reading(self):
        self.reads += 1
        return ScaleReading(float(self.reads), True, 0.0)

    def _tare(self):
        pass

    def _zero(self):
        pass


def started(dev):
    dev.configure()
    dev.activate()
    return dev


def test_every_nth_call_fails_and_the_device_must_be_recovered():
    scale = started(CountingScale())
    record = inject(scale, FaultSpec("scale", "reading", "disconnected", every=3))
    assert scale.reading().grams == 1.0 and scale.reading().grams == 2.0
    with pytest.raises(DeviceDisconnected, match=r"scale: reading: injected disconnected \(call 3\)"):
        scale.reading()
    assert scale.state is LifecycleState.FAULT and scale.reads == 2  # the backend never saw call 3
    with pytest.raises(LifecycleError):
        scale.reading()
    scale.recover()
    assert scale.reading().grams == 3.0
    assert record.log == [3] and record.injected == 1


def test_at_and_times_limit_the_injection_and_other_operations_pass():
    scale = started(CountingScale())
    record = inject(scale, FaultSpec("scale", "reading", "timeout", at=(1,), every=2, times=2))
    with pytest.raises(DeviceTimeout):
        scale.reading()
    scale.recover()
    with pytest.raises(DeviceTimeout):
        scale.reading()  # call 2: every 2nd
    scale.recover()
    for _ in range(4):
        scale.reading()  # times=2 reached: no more
    scale.tare()
    assert record.injected == 2 and record.calls == 6


def test_bad_specs_are_refused():
    with pytest.raises(ValueError, match="unknown fault error 'melt'"):
        FaultSpec("scale", "reading", "melt", every=2)
    with pytest.raises(ValueError):
        FaultSpec("scale", "reading", "timeout", at=(0,))
