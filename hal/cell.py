"""The cell a run acts through: its devices by name and where things are.

The runner builds one from a deployment and hands it to the tree builders; tests
build small ones by hand. Nothing reads a global for devices.
"""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field

from hal.errors import HalError
from hal.interfaces import (
    Arm,
    Device,
    GroundTruth,
    LifecycleState,
    ParallelGripper,
    ProductCatalog,
    RGBDCamera,
    Scale,
    SuctionCup,
)
from hal.registry import BackendContext, LocationInfo

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RecognitionStationInfo:
    present_point: tuple[float, float, float]
    cameras: tuple[str, ...]


@dataclass
class Cell:
    devices: dict[str, Device]
    locations: dict[str, LocationInfo]
    recognition: RecognitionStationInfo
    context: BackendContext | None = None
    _closed: bool = field(default=False, repr=False)

    def _one(self, kind: type, required: bool = True):
        found = [d for d in self.devices.values() if isinstance(d, kind)]
        if not found:
            if required:
                raise LookupError(f"the cell has no {kind.role} device")
            return None
        return found[0]

    @property
    def arm(self) -> Arm:
        return self._one(Arm)

    @property
    def suction(self) -> SuctionCup:
        return self._one(SuctionCup)

    @property
    def gripper(self) -> ParallelGripper | None:
        return self._one(ParallelGripper, required=False)

    @property
    def catalog(self) -> ProductCatalog:
        return self._one(ProductCatalog)

    @property
    def ground_truth(self) -> GroundTruth | None:
        return self._one(GroundTruth, required=False)

    def without_ground_truth(self) -> "Cell":
        """The cell a tree is given: every device but the simulator's ground truth, which
        only the runner holds, to score a run (a behaviour cannot reach what it may not know)."""
        devices = {n: d for n, d in self.devices.items() if not isinstance(d, GroundTruth)}
        return dataclasses.replace(self, devices=devices)

    def camera(self, name: str) -> RGBDCamera:
        dev = self.devices[name]
        if not isinstance(dev, RGBDCamera):
            raise TypeError(f"device {name!r} is a {dev.role}, not a camera")
        return dev

    def cameras_of(self, location: str) -> list[RGBDCamera]:
        return [self.camera(n) for n in self.locations[location].cameras]

    def scale_of(self, location: str) -> Scale | None:
        name = self.locations[location].scale
        return None if name is None else self.devices[name]  # type: ignore[return-value]

    def source(self) -> str:
        return next(n for n, loc in self.locations.items() if loc.kind == "source")

    def storage(self) -> list[str]:
        return [n for n, loc in self.locations.items() if loc.kind == "storage"]

    def boxes(self) -> list[str]:
        """The order boxes of a pick task, in deployment order."""
        return [n for n, loc in self.locations.items() if loc.kind == "box"]

    def start(self) -> None:
        """Configure and activate every device; on failure close what was started, then raise."""
        try:
            for dev in self.devices.values():
                if dev.state is LifecycleState.UNCONFIGURED:
                    dev.configure()
                if dev.state is LifecycleState.INACTIVE:
                    dev.activate()
        except Exception:
            self.close()
            raise

    def close(self) -> None:
        """Deactivate and close every device (last started, first closed), then shared resources."""
        if self._closed:
            return
        self._closed = True
        for dev in reversed(list(self.devices.values())):
            try:
                if dev.state is LifecycleState.ACTIVE:
                    dev.deactivate()
            except HalError as exc:
                log.warning("deactivating %s: %s", dev.name, exc)
            try:
                dev.close()
            except HalError as exc:
                log.warning("closing %s: %s", dev.name, exc)
        if self.context is not None:
            self.context.close_shared()

    def __enter__(self) -> "Cell":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
