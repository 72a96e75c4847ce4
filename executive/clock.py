"""Where time comes from. Logic that a test must control asks a Clock, never time.time().

`WallClock` is a real cell's monotonic time; `SourceClock` reads another source (the
simulator's seconds); `ManualClock` is advanced by hand in tests.
"""
from __future__ import annotations

import time
from typing import Callable, Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds on a monotonic scale; only differences are meaningful."""
        ...


class WallClock:
    def now(self) -> float:
        return time.monotonic()


class SourceClock:
    def __init__(self, source: Callable[[], float]) -> None:
        self._source = source

    def now(self) -> float:
        return float(self._source())


class ManualClock:
    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def advance(self, seconds: float) -> None:
        if seconds < 0:
            raise ValueError("a clock does not go backwards")
        self._t += seconds
