"""HAL backends on the pybullet work-cell (`backend = "sim"`).

All sim devices of one deployment share one `SimWorld`, built lazily from the
deployment's `[sim]` section and its locations the first time a device is configured.
These are the only HAL classes that know pybullet; they translate pybullet's errors
into HAL errors like any real backend.
"""
from __future__ import annotations

import functools
from typing import Any, ClassVar

import numpy as np
from sim.pb import p

from hal.actions import Action, Routine, SimulatedAction
from hal.errors import DeviceFault, ProtocolError
from hal.interfaces import (
    Arm,
    GroundTruth,
    ParallelGripper,
    ProductCatalog,
    RGBDCamera,
    Scale,
    SuctionCup,
)
from hal.registry import BackendContext, Option
from hal.safety import SafetyEnvelope
from hal.types import (
    GripperReading,
    GuardedMoveResult,
    Intrinsics,
    Pose,
    ProductItem,
    RGBDFrame,
    ScaleReading,
    SuctionReading,
    ToolSpec,
)
from sim.layout import BinSpec, CellLayout, RecognitionStation
from sim.arc_items import ItemError, arc_object_set, item_spec, read_items
from sim.objects import ObjectSpec, default_object_set
from sim.product_images import render_product_images, studio_images
from sim.render import cam_to_world
from sim.sensors import ScaleSensor, suction_sensor
from sim.world import TOOLS as SIM_TOOLS
from sim.world import TIME_STEP, SimWorld

WORLD_KEY = "sim.world"
VACUUM_RISE_S = 0.1  # seconds for the cup's vacuum to build up once the pump is on
RELEASE_S = 0.25  # seconds for a let-go object to settle (60 physics steps)
READ_SETTLE_S = 0.1  # a jaw reading waits at most this long for the fingers to stop

SIM_SECTION_OPTIONS: dict[str, Option] = {
    "seed": Option(int, 0, "seed of the scene: objects, poses, noise", minimum=0),
    "objects": Option(int, 10, "number of objects in the source bin", minimum=1),
    "porous_fraction": Option(float, 0.1, "share of objects suction cannot seal on"),
    "depth_noise": Option(float, 0.0, "std dev of depth noise, metres"),
    "camera_width": Option(int, 640, "overhead camera width, pixels (height is 3/4 of it)", minimum=16),
    "camera_noise": Option(bool, True, "SR300-like depth noise and holes (edges, dark, transparent), colour noise"),
    "object_set": Option(str, "arc", "what the scene holds: 'arc' (the ARC 2017 items, half known, half novel; "
                                     "the catalog lists all of them) or 'blobs' (random_urdfs shapes, one colour each)"),
    "items": Option(str, None, "folder of ARC items (default: $PICKFIRST_ARC_DATA/items, else ../shared/data/arc2017/items)"),
    "fill": Option(dict, None, "objects dropped into each location, e.g. {bin-a = 10, bin-b = 10} "
                               "(default: `objects` into the source)"),
}


def sim_settings(context: BackendContext) -> dict[str, Any]:
    section = dict(context.sections.get("sim", {}))
    settings = {k: section.get(k, opt.default) for k, opt in SIM_SECTION_OPTIONS.items()}
    settings.update({k: v for k, v in context.overrides.items() if k in SIM_SECTION_OPTIONS and v is not None})
    return settings


def build_world(context: BackendContext) -> SimWorld:
    """The one simulator of a deployment, from its locations and `[sim]` section."""
    s = sim_settings(context)
    bins = []
    source = None
    for loc in context.locations.values():
        color = (0.2, 0.25, 0.5, 1.0) if loc.kind == "source" else (0.55, 0.55, 0.6, 1.0)
        bins.append(BinSpec(loc.name, tuple(loc.center), tuple(loc.size), loc.wall_height, color=color))
        if loc.kind == "source":
            source = loc.name
    station_point = tuple(context.sections.get("recognition", {}).get("present_point", (0.6, 0.0, 0.5)))
    layout = CellLayout(bins=tuple(bins), station=RecognitionStation(present_point=station_point))
    fill = _fill(s["fill"], context) if s["fill"] else None
    count = sum(fill.values()) if fill else s["objects"]
    objects, catalog = _object_set(s, count)
    width = int(s["camera_width"])
    world = SimWorld(layout, objects, seed=s["seed"], source=source or bins[0].name,
                     depth_noise=s["depth_noise"], camera_resolution=(width, width * 3 // 4), fill=fill,
                     camera_noise=bool(s["camera_noise"]))
    world.catalog = catalog
    return world


def _object_set(s: dict[str, Any], count: int) -> tuple[list[ObjectSpec], list[ObjectSpec]]:
    """The scene's objects and the catalog's items, as `[sim] object_set` says."""
    kind = s["object_set"]
    if kind == "blobs":
        objects = default_object_set(s["seed"], count, porous_fraction=s["porous_fraction"])
        return objects, objects
    if kind != "arc":
        raise DeviceFault("sim", "configure", f"[sim] object_set: expected 'arc' or 'blobs', got {kind!r}")
    try:
        items = read_items(s["items"])
        objects = arc_object_set(items, s["seed"], count)
        catalog = [item_spec(info) for info in items]
    except ItemError as exc:
        raise DeviceFault("sim", "configure", str(exc)) from exc
    return objects, catalog


def _fill(fill: dict, context: BackendContext) -> dict[str, int]:
    """`[sim] fill`, checked: known locations, non-negative counts."""
    out = {}
    for name, count in fill.items():
        if name not in context.locations:
            raise DeviceFault("sim", "configure", f"[sim] fill: no location {name!r}; "
                                                  f"locations are {sorted(context.locations)}")
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise DeviceFault("sim", "configure", f"[sim] fill.{name}: expected a non-negative integer, got {count!r}")
        out[name] = count
    return out


def shared_world(context: BackendContext) -> SimWorld:
    return context.shared(WORLD_KEY, functools.partial(build_world, context), close=SimWorld.close)


class _SimDevice:
    """Mixin: holds the context and resolves the shared world at configure time."""

    OPTIONS: ClassVar[dict[str, Option]] = {}
    SECTIONS: ClassVar[dict[str, dict[str, Option]]] = {"sim": SIM_SECTION_OPTIONS}
    world: SimWorld

    def _bind(self, context: BackendContext) -> None:
        self._context = context

    def _on_configure(self) -> None:
        try:
            self.world = shared_world(self._context)
        except p.error as exc:  # pybullet's own error type
            raise DeviceFault(self.name, "configure", f"pybullet: {exc}") from exc  # type: ignore[attr-defined]

    def _call(self, operation, fn, *args, **kwargs):
        """Every operation holds the world's lock: emulators may serve the same world from other threads."""
        world = getattr(self, "world", None)
        if world is None:  # not configured: the base class says so
            return super()._call(operation, fn, *args, **kwargs)  # type: ignore[misc]
        with world.lock:
            return super()._call(operation, fn, *args, **kwargs)  # type: ignore[misc]

    def _begin(self, operation, factory, *args):
        world = getattr(self, "world", None)
        if world is None:
            return super()._begin(operation, factory, *args)  # type: ignore[misc]
        with world.lock:
            return super()._begin(operation, factory, *args)  # type: ignore[misc]

    def _action(self, operation: str, routine: Routine) -> Action:
        """Sim actions run on simulated time: each slice is a physics step (or a call that
        takes none), under the world's lock."""
        return SimulatedAction(self, operation, routine, lock=self.world.lock)


class SimArm(_SimDevice, Arm):
    """The floating end-effector as an arm: straight-line TCP moves at the commanded speed."""

    OPTIONS = {
        "home": Option(list, None, "home TCP position [x, y, z], metres (default: the layout's)"),
        "speed": Option((int, float), None, "default TCP speed, m/s (default: the safety limit)"),
    }

    def __init__(self, name: str, safety: SafetyEnvelope, context: BackendContext,
                 home: list | None = None, speed: float | None = None) -> None:
        Arm.__init__(self, name, safety, speed)
        self._bind(context)
        self._home = home

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> "SimArm":
        return cls(name, context.safety, context, options.get("home"), options.get("speed"))

    def _on_configure(self) -> None:
        super()._on_configure()
        self._tool = self.world.tool

    def _tools(self) -> tuple[str, ...]:
        return SIM_TOOLS

    def _accept_tool(self, spec: ToolSpec) -> None:
        if spec.name not in SIM_TOOLS:
            raise ValueError(f"{self.name}: the sim arm carries the tools {list(SIM_TOOLS)}; "
                             f"a declared tool must be one of them, got {spec.name!r}")

    def _set_tool(self, name: str) -> None:
        self._start_set_tool(name).wait()

    def _start_set_tool(self, name: str) -> Action[None]:
        return self._action("set_tool", self._changing_tool(name))

    def _changing_tool(self, name: str) -> Routine:
        try:
            yield from self.world.set_tool_steps(name)
        except RuntimeError as exc:  # holding something: a tool change would drop it
            raise DeviceFault(self.name, "set_tool", str(exc)) from exc

    def _pose(self) -> Pose:
        return Pose.from_arrays(*self.world.tool_pose())

    def _joints(self) -> tuple[float, ...]:
        pos, orn = self.world.tool_pose()  # a floating tool: its "joints" are its 7 pose coordinates
        return tuple(float(v) for v in (*pos, *orn))

    def _move_to(self, target: Pose, speed: float) -> Pose:
        return self._start_move_to(target, speed).wait()

    def _guarded_move(self, target: Pose, speed: float) -> GuardedMoveResult:
        return self._start_guarded_move(target, speed).wait()

    def _start_move_to(self, target: Pose, speed: float) -> Action[Pose]:
        return self._action("move_to", self._moving(target, speed, guarded=False))

    def _start_guarded_move(self, target: Pose, speed: float) -> Action[GuardedMoveResult]:
        return self._action("guarded_move", self._moving(target, speed, guarded=True))

    def _moving(self, target: Pose, speed: float, guarded: bool) -> Routine:
        """The tool along a straight line, one physics step per slice; stopped, it stays put."""
        hit, pos, orn, travelled = yield from self.world.move_tool_steps(target.position, target.orientation,
                                                                         speed, guarded, self.safety.max_acceleration)
        if guarded:
            return GuardedMoveResult(hit, Pose.from_arrays(pos, orn), travelled)
        return Pose.from_arrays(pos, orn)

    def _home_pose(self) -> Pose:
        home = self._home if self._home is not None else self.world.layout.home
        return Pose.from_arrays(home, (1.0, 0.0, 0.0, 0.0))  # tool axis pointing down


class SimSuctionCup(_SimDevice, SuctionCup):
    """Vacuum on the effector's cup; seals only as `sim.suction_model` allows."""

    def __init__(self, name: str, context: BackendContext) -> None:
        SuctionCup.__init__(self, name)
        self._bind(context)

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> "SimSuctionCup":
        return cls(name, context)

    def _reading(self) -> SuctionReading:
        """The pressure sensor: the physical vacuum plus noise; the seal flag is the
        controller's threshold on that reading, as a real one decides it."""
        e = self.world.effector
        vacuum = suction_sensor(e.vacuum_kpa(), self._rng) if e.suction_on else 0.0
        return SuctionReading(vacuum, vacuum >= e.cup.min_vacuum_kpa, e.suction_on, self.world.time)

    def _on_configure(self) -> None:
        super()._on_configure()
        self._rng = np.random.default_rng([int(sim_settings(self._context)["seed"]), 7])

    def _set(self, on: bool) -> SuctionReading:
        return self._start_set(on).wait()

    def _release(self) -> SuctionReading:
        return self._set(False)

    def _start_set(self, on: bool) -> Action[SuctionReading]:
        return self._action("on" if on else "off", self._switching(on))

    def _start_release(self) -> Action[SuctionReading]:
        return self._action("release", self._switching(False))

    def _switching(self, on: bool) -> Routine:
        """Vacuum on: the seal forms (or not) as the cup meets the surface, and the
        vacuum takes `VACUUM_RISE_S` to build up before the reading. Off: the object
        settles where it was let go (`RELEASE_S`)."""
        if on:
            self.world.activate_suction()
            yield from self.world.step_routine(int(round(VACUUM_RISE_S / TIME_STEP)))
        else:
            self.world.effector.release()
            yield from self.world.step_routine(int(round(RELEASE_S / TIME_STEP)))
        return self._reading()

    def _on_deactivate(self) -> None:
        self.world.effector.release()


class SimGripper(_SimDevice, ParallelGripper):
    """The world's parallel jaws (sim/jaws.py): they hold by friction and finger force.

    The arm moves them when its tool is "gripper"; `object_detected` means the fingers
    stopped on something before closing fully.
    """

    OPTIONS = {"max_width": Option((int, float), None, "full opening, metres (default: the jaws' own)")}

    def __init__(self, name: str, context: BackendContext, max_width: float | None = None) -> None:
        ParallelGripper.__init__(self, name)
        self._bind(context)
        self.max_width = None if max_width is None else float(max_width)

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> "SimGripper":
        return cls(name, context, options.get("max_width"))

    def _on_configure(self) -> None:
        super()._on_configure()
        if self.max_width is None:
            self.max_width = self.world.jaws.max_width

    def _full_opening(self) -> float:
        return float(self.max_width)

    def _open(self, width: float | None) -> GripperReading:
        return self._start_open(width).wait()

    def _close_jaws(self, force: float | None) -> GripperReading:
        return self._start_close_jaws(force).wait()

    def _start_open(self, width: float | None) -> Action[GripperReading]:
        w = self.max_width if width is None else float(np.clip(width, 0.0, self.max_width))
        return self._action("open", self._stroke(self.world.jaws.open_steps(w)))

    def _start_close_jaws(self, force: float | None) -> Action[GripperReading]:
        return self._action("close_jaws", self._stroke(self.world.jaws.close_steps(), closing=True))

    def _stroke(self, steps: Routine, closing: bool = False) -> Routine:
        yield from steps
        if closing:
            self.world.note_picked()
        return self._reading()

    def _reading(self) -> GripperReading:
        """The finger gap, once the fingers are still (waiting at most `READ_SETTLE_S`: a
        reading is a quick call, and the tick it is made in stays short)."""
        r = self.world.jaws.reading(max_steps=int(round(READ_SETTLE_S / TIME_STEP)))
        return GripperReading(r.width, r.object_detected, self.world.time)


class SimScale(_SimDevice, Scale):
    """A scale under a bin: the masses resting in it through a load-cell model
    (`sim.sensors.ScaleSensor`: noise, settling after a change, drift, unstable while the
    arm presses on the bin), and a tare."""

    OPTIONS = {
        "location": Option(str, doc="the location (bin) this scale is under"),
        "noise_grams": Option((int, float), 1.0, "std dev of reading noise, grams"),
        "settle_s": Option((int, float), 1.2, "seconds a reading stays unstable after the load changes"),
    }

    def __init__(self, name: str, context: BackendContext, location: str, noise_grams: float = 1.0,
                 settle_s: float = 1.2) -> None:
        Scale.__init__(self, name)
        self._bind(context)
        self.location = location
        self.noise_grams = float(noise_grams)
        self.settle_s = float(settle_s)
        self._offset = 0.0
        self._sensor: ScaleSensor | None = None  # built at configure, seeded from the scene

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> "SimScale":
        return cls(name, context, options["location"], options.get("noise_grams", 1.0), options.get("settle_s", 1.2))

    def _on_configure(self) -> None:
        super()._on_configure()
        seed = int(sim_settings(self._context)["seed"])
        self._sensor = ScaleSensor(np.random.default_rng([seed, sum(map(ord, self.name))]),
                                   noise_grams=self.noise_grams, settle_s=self.settle_s)
        try:
            self.world.layout.bin(self.location)
        except KeyError as exc:
            raise DeviceFault(self.name, "configure", str(exc)) from exc

    def _gross(self) -> tuple[float, bool]:
        contents = self.world.contents(self.location)  # one contact search for both questions
        kg, still = self.world.bin_mass(self.location, contents)
        assert self._sensor is not None
        return self._sensor.read(kg * 1000.0, self.world.time, self.world.tool_touches(self.location, contents), still)

    def _reading(self) -> ScaleReading:
        grams, stable = self._gross()
        return ScaleReading(grams - self._offset, stable, self.world.time)

    def _pass(self, seconds: float) -> Routine:
        yield from self.world.step_routine(max(1, int(round(seconds / TIME_STEP))))

    def _tare(self) -> None:
        self._offset = self._gross()[0]

    def _zero(self) -> None:
        self._offset = self._gross()[0]


class SimCamera(_SimDevice, RGBDCamera):
    """One of the world's cameras (`camera = "tote-0"`, ...), rendered on capture."""

    OPTIONS = {"camera": Option(str, doc="the simulated camera's name, e.g. 'tote-0' or 'recognition-0'")}

    def __init__(self, name: str, context: BackendContext, camera: str) -> None:
        RGBDCamera.__init__(self, name)
        self._bind(context)
        self.camera_name = camera

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> "SimCamera":
        return cls(name, context, options["camera"])

    @property
    def serial(self) -> str:
        return f"sim-{self.camera_name}"

    def _on_configure(self) -> None:
        super()._on_configure()
        if self.camera_name not in self.world.cameras:
            raise DeviceFault(self.name, "configure",
                              f"no simulated camera {self.camera_name!r}; there are {sorted(self.world.cameras)}")
        self._spec = self.world.cameras[self.camera_name]
        self._pose_matrix = cam_to_world(self._spec)

    def _capture(self) -> RGBDFrame:
        try:
            color, depth = self.world.render(self.camera_name)
        except p.error as exc:  # type: ignore[attr-defined]
            raise ProtocolError(self.name, "capture", f"pybullet render failed: {exc}") from exc
        return RGBDFrame(color, depth, self._intrinsics(), self._pose_matrix.copy(), self.world.time, self.serial)

    def _intrinsics(self) -> Intrinsics:
        s = self._spec
        return Intrinsics(s.width, s.height, s.fx, s.fy, s.cx, s.cy)

    def _pose(self) -> np.ndarray:
        return self._pose_matrix.copy()


class SimCatalog(_SimDevice, ProductCatalog):
    """The scene's product catalog with masses: for ARC items every item of the set (most
    are not in the bin), each with its real photo and studio renders; for blobs the
    scene's objects, rendered in flat colour."""

    OPTIONS = {"image_size": Option(int, 160, "product image side, pixels")}

    def __init__(self, name: str, context: BackendContext, image_size: int = 160) -> None:
        ProductCatalog.__init__(self, name)
        self._bind(context)
        self.image_size = int(image_size)
        self._cache: list[ProductItem] | None = None

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> "SimCatalog":
        return cls(name, context, options.get("image_size", 160))

    def _items(self) -> list[ProductItem]:
        if self._cache is None:
            self._cache = [ProductItem(spec.name, spec.mass, self._images(spec), spec.known)
                           for spec in self.world.catalog]
        return list(self._cache)

    def _images(self, spec: ObjectSpec) -> list[np.ndarray]:
        if spec.texture is None:  # a blob: six flat-colour views
            return render_product_images(spec, self.image_size)
        return studio_images(spec, self.image_size)


class SimGroundTruth(_SimDevice, GroundTruth):
    """The simulator's own view, for scoring a run."""

    def __init__(self, name: str, context: BackendContext) -> None:
        GroundTruth.__init__(self, name)
        self._bind(context)

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> "SimGroundTruth":
        return cls(name, context)

    def _held_object(self) -> str | None:
        return self.world.held_object()

    def _last_picked(self) -> str | None:
        body = self.world.last_held
        return None if body is None else self.world.name_of(body)

    def _contents(self, location: str) -> list[str]:
        return self.world.contents(location)

    def _sim_time(self) -> float:
        return self.world.time

    def _let_time_pass(self, seconds: float) -> None:
        steps = int(seconds / TIME_STEP + 1e-6)
        if steps > 0:
            self.world.step(steps)
