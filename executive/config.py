"""Deployment files: TOML, validated completely before anything is started.

A deployment names the cell's devices (each with a role, a registered backend and that
backend's options), its locations (the source tote and the storage bins, with their
cameras and scales), the recognition station, the safety envelope and run settings.
Every problem is reported as one `ConfigError` naming the file, the key and what was
expected, e.g.

    deployments/lab.toml: devices.arm.backend: unknown backend 'abb2' for role 'arm' (expected one of: sim)
"""
from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hal import registry
from hal.interfaces import ROLES
from hal.registry import REQUIRED, LocationInfo, Option
from hal.faults import ERRORS as FAULT_ERRORS
from hal.faults import FaultSpec
from hal.safety import SafetyEnvelope, WorkspaceBox
from hal.types import Pose, ToolSpec
from trees.context import MotionSettings, PolicySettings

DEFAULT_DEPLOYMENT = Path(__file__).resolve().parents[1] / "deployments" / "sim.toml"

TOP_LEVEL = {"deployment", "run", "safety", "locations", "recognition", "devices", "planner", "perception", "faults",
             "policy", "tools", "motion"}


class ConfigError(Exception):
    """A deployment file is unusable; the message is one line for a person."""

    def __init__(self, file: str | Path, key: str, expected: str) -> None:
        self.file, self.key, self.expected = str(file), key, expected
        super().__init__(f"{file}: {key}: {expected}" if key else f"{file}: {expected}")


@dataclass(frozen=True)
class DeviceConfig:
    name: str
    role: str
    backend: str
    options: dict[str, Any]


@dataclass(frozen=True)
class RunConfig:
    clock: str = "wall"  # "wall" or "sim"
    budget_s: float = 600.0
    max_attempts: int = 60
    tick_s: float = 0.05  # the tree is ticked every tick_s seconds of `clock`


@dataclass(frozen=True)
class PlannerConfig:
    """The paper's task-planner heuristics; every value can be set in `[planner]`."""

    suppression_radius: float = 0.02  # metres: no retry of a primitive this close to its failure
    leak_suppression_radius: float = 0.06  # metres: ...and this close after a leak (contact, partial vacuum)
    leaky_look_factor: float = 0.2  # suction spots the colour of a surface that leaked score this much
    alternatives: int = 3  # proposals handed to the tree per attempt (speed picking)
    alternative_spacing: float = 0.03  # metres between those alternatives
    suction_first_s: float = 180.0  # at the start of a task, grasp primitives are scaled by...
    grasp_gamma_early: float = 0.5  # ...this factor
    failure_window_s: float = 180.0  # failures of a primitive counted over this window
    gamma_after_2_failures: float = 0.5  # gamma of a primitive with 2 or 3 failures in the window
    gamma_after_more_than_3: float = 0.25  # gamma of a primitive with more than 3 failures


@dataclass(frozen=True)
class PerceptionConfig:
    heightmap_resolution: float = 0.002
    max_proposals: int = 100  # per view: enough to cover every object, so suppression leaves alternatives
    proposal_spacing_px: int = 12  # non-maximum suppression radius, pixels
    lip_margin_px: int = 6  # suction spots at least this far inside an object's image outline
    seal_check: bool = True  # re-score suction proposals by a seal check on the depth (perception.suction_quality)
    max_grasp_proposals: int = 30  # parallel-jaw grasps proposed per perception
    grasp_spacing_cells: int = 10  # grasp centres at least this far apart, heightmap cells
    target_weight: float = 0.7  # pick task: share of a proposal's score that depends on looking like a target
    empty_cells: int = 60  # fewer foreground heightmap cells than this: the source is empty (60 cells of 2 mm: 2.4 cm²)
    depthless_below_cells: int = 1200  # fewer than this (a few small objects left): look again for objects without depth
    finger_margin: float = 0.004  # metres: a grasp's finger footprint is checked this much longer at each end
    floor_grasp_height: float = 0.008  # metres: a thin object this tall, fingers on the floor beside it (0 = off)
    recognizer: str = "colour"  # "colour": the training-free matcher; else a trained model's method (docs/recognition-nets.md)
    recognition_model: str = ""  # its model file, relative to the deployment file ("" = the model shipped for "two-stage")
    suction: str = "baseline"  # suction affordances: "baseline" (normal variance) or "fcn" (a trained SuctionFCN)
    suction_model: str = ""  # the FCN's model file, relative to the deployment file ("" = the shipped one)
    grasp: str = "baseline"  # grasp scores: "baseline" (the geometry's) or "fcn" (a trained GraspFCN re-scores them)
    grasp_model: str = ""  # the FCN's model file, as suction_model
    device: str = "cpu"  # where the trained networks run: "cpu", "cuda" or "cuda:N"

    #: Fields that may be 0 (every other number must be positive).
    MAY_BE_ZERO = ("lip_margin_px", "finger_margin", "floor_grasp_height", "depthless_below_cells")
    #: The values a text field may take (None: any text).
    CHOICES = {"recognizer": ("colour", "nn", "siamese", "two-stream", "ge", "n-net", "k-net", "two-stage"),
               "recognition_model": None, "suction": ("baseline", "fcn"), "suction_model": None,
               "grasp": ("baseline", "fcn"), "grasp_model": None, "device": None}


@dataclass
class Deployment:
    path: Path
    name: str
    description: str
    run: RunConfig
    safety: SafetyEnvelope
    locations: dict[str, LocationInfo]
    present_point: tuple[float, float, float]
    recognition_cameras: tuple[str, ...]
    devices: dict[str, DeviceConfig]
    planner: PlannerConfig
    perception: PerceptionConfig
    sections: dict[str, dict[str, Any]] = field(default_factory=dict)  # backend-owned sections, e.g. [sim]
    faults: tuple[FaultSpec, ...] = ()  # injected device faults, to rehearse recovery
    raw: dict[str, Any] = field(default_factory=dict)
    policy: PolicySettings = field(default_factory=PolicySettings)  # [policy]: the tree's thresholds
    motion: MotionSettings = field(default_factory=MotionSettings)  # [motion]: heights, stand-offs, speeds
    tools: tuple[ToolSpec, ...] = ()  # [tools.NAME]: the arm's tools, the first active after configure


# -- small validators ----------------------------------------------------------------
_TYPE_NAMES = {int: "an integer", float: "a number", str: "a string", bool: "true or false", list: "an array",
               dict: "a table"}


def _type_ok(value: Any, kind: type | tuple[type, ...]) -> bool:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if isinstance(value, bool) and bool not in kinds:
        return False
    if float in kinds and isinstance(value, int) and not isinstance(value, bool):
        return True
    return isinstance(value, kinds)


def _describe(kind: type | tuple[type, ...]) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if set(kinds) == {int, float}:
        return "a number"
    return " or ".join(_TYPE_NAMES.get(k, k.__name__) for k in kinds)


class _Reader:
    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, expected: str) -> ConfigError:
        return ConfigError(self.path, key, expected)

    def table(self, parent: dict, key: str, prefix: str, required: bool = True) -> dict:
        full = f"{prefix}.{key}" if prefix else key
        if key not in parent:
            if required:
                raise self.fail(full, "missing; expected a table")
            return {}
        value = parent[key]
        if not isinstance(value, dict):
            raise self.fail(full, f"expected a table, got {type(value).__name__}")
        return value

    def get(self, table: dict, key: str, prefix: str, kind: type | tuple[type, ...], default: Any = REQUIRED,
            choices: tuple | None = None, positive: bool = False, non_negative: bool = False) -> Any:
        full = f"{prefix}.{key}" if prefix else key
        if key not in table:
            if default is REQUIRED:
                raise self.fail(full, f"missing; expected {_describe(kind)}")
            return default
        value = table[key]
        if not _type_ok(value, kind):
            raise self.fail(full, f"expected {_describe(kind)}, got {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise self.fail(full, f"expected a finite number, got {value!r}")
        if choices is not None and value not in choices:
            raise self.fail(full, f"expected one of {', '.join(map(repr, choices))}, got {value!r}")
        if positive and not value > 0:
            raise self.fail(full, f"expected a positive number, got {value!r}")
        if non_negative and not value >= 0:
            raise self.fail(full, f"expected a number >= 0, got {value!r}")
        return float(value) if kind == float else value

    def vector(self, table: dict, key: str, prefix: str, n: int, default: Any = REQUIRED,
               positive: bool = False) -> tuple[float, ...]:
        full = f"{prefix}.{key}" if prefix else key
        value = self.get(table, key, prefix, list, default)
        if value is default and default is not REQUIRED:
            return default
        if len(value) != n or not all(_type_ok(v, float) for v in value) or not all(math.isfinite(v) for v in value):
            raise self.fail(full, f"expected an array of {n} numbers, got {value!r}")
        if positive and not all(v > 0 for v in value):
            raise self.fail(full, f"expected {n} positive numbers, got {value!r}")
        return tuple(float(v) for v in value)

    def names(self, table: dict, key: str, prefix: str, default: Any = REQUIRED) -> list[str]:
        full = f"{prefix}.{key}" if prefix else key
        value = self.get(table, key, prefix, list, default)
        if not all(isinstance(v, str) for v in value):
            raise self.fail(full, f"expected an array of device names (strings), got {value!r}")
        return list(value)

    def no_extra(self, table: dict, allowed: set[str], prefix: str) -> None:
        for key in table:
            if key not in allowed:
                full = f"{prefix}.{key}" if prefix else key
                raise self.fail(full, f"unknown key; expected one of {', '.join(sorted(allowed))}")

    def options(self, table: dict, spec: dict[str, Option], prefix: str, skip: set[str] = frozenset()) -> dict:
        out = {}
        for key in table:
            if key in skip:
                continue
            if key not in spec:
                allowed = ", ".join(sorted(spec)) or "none"
                raise self.fail(f"{prefix}.{key}", f"unknown option; this backend takes: {allowed}")
        for key, opt in spec.items():
            value = self.get(table, key, prefix, opt.kind, opt.default)
            if opt.minimum is not None and isinstance(value, (int, float)) and not isinstance(value, bool) \
                    and value < opt.minimum:
                raise self.fail(f"{prefix}.{key}", f"expected at least {opt.minimum:g}, got {value!r}")
            if value is not None:
                out[key] = value
        return out


# -- the loader ----------------------------------------------------------------------
def load_deployment(path: str | Path) -> Deployment:
    """Read and validate a deployment file. Raises ConfigError; starts nothing."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(path, "", f"cannot read the file ({exc.strerror or exc})") from exc
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "", f"not valid TOML ({exc})") from exc
    return parse_deployment(raw, path)


def parse_deployment(raw: dict[str, Any], path: Path) -> Deployment:
    r = _Reader(path)
    devices = _devices(r, raw)
    backend_sections = _backend_sections(devices)
    r.no_extra(raw, TOP_LEVEL | set(backend_sections), "")

    meta = r.table(raw, "deployment", "")
    r.no_extra(meta, {"name", "description"}, "deployment")
    name = r.get(meta, "name", "deployment", str)
    description = r.get(meta, "description", "deployment", str, "")

    run_t = r.table(raw, "run", "", required=False)
    r.no_extra(run_t, {"clock", "budget_s", "max_attempts", "tick_s"}, "run")
    run = RunConfig(
        clock=r.get(run_t, "clock", "run", str, "wall", choices=("wall", "sim")),
        budget_s=r.get(run_t, "budget_s", "run", float, 600.0, positive=True),
        max_attempts=r.get(run_t, "max_attempts", "run", int, 60, positive=True),
        tick_s=r.get(run_t, "tick_s", "run", float, 0.05, positive=True),
    )

    safety = _safety(r, raw)
    locations = _locations(r, raw, devices)

    rec = r.table(raw, "recognition", "")
    r.no_extra(rec, {"present_point", "cameras"}, "recognition")
    present_point = r.vector(rec, "present_point", "recognition", 3)
    rec_cams = r.names(rec, "cameras", "recognition")
    if not rec_cams:
        raise r.fail("recognition.cameras", "expected at least one camera device name")
    for cam in rec_cams:
        _expect_device(r, devices, cam, "camera", "recognition.cameras")

    for role in ("arm", "suction", "catalog"):
        if not any(d.role == role for d in devices.values()):
            raise r.fail("devices", f"expected a device with role = {role!r}")
    if run.clock == "sim" and not any(d.role == "ground_truth" for d in devices.values()):
        raise r.fail("run.clock", "'sim' needs a device with role = 'ground_truth' (the simulator's clock)")

    planner = _settings(r, raw, "planner", PlannerConfig)
    policy = _settings(r, raw, "policy", PolicySettings)
    motion = _settings(r, raw, "motion", MotionSettings)
    for speed in MOTION_SPEEDS:  # a speed the envelope refuses would fail every such motion at run time
        if getattr(motion, speed) > safety.max_speed + 1e-12:
            raise r.fail(f"motion.{speed}", f"at most safety.max_speed ({safety.max_speed} m/s), "
                                            f"got {getattr(motion, speed)} m/s")
    tools = _tools(r, raw, devices)
    perception = _affordance_models(r, _recognition_model(r, _settings(r, raw, "perception", PerceptionConfig)))

    sections = {}
    for sec, spec in backend_sections.items():
        table = r.table(raw, sec, "", required=False)
        sections[sec] = r.options(table, spec, sec)
    sections["recognition"] = {"present_point": present_point}

    faults = _faults(r, raw, devices)
    return Deployment(path, name, description, run, safety, locations, present_point, tuple(rec_cams), devices,
                      planner, perception, sections, faults, raw, policy, motion, tools)


#: The model `recognizer = "two-stage"` uses when the deployment names none (docs/recognition-nets.md).
SHIPPED_RECOGNITION_MODEL = Path(__file__).resolve().parents[1] / "perception" / "models" / "recognition-two-stage.pt"


def _recognition_model(r: _Reader, perception: PerceptionConfig) -> PerceptionConfig:
    """The model file of a learned recognizer, resolved against the deployment file's folder; it must exist."""
    if perception.recognizer == "colour":
        return perception
    if perception.recognition_model:
        path = Path(perception.recognition_model).expanduser()
        if not path.is_absolute():
            path = r.path.parent / path
    elif perception.recognizer == "two-stage":
        path = SHIPPED_RECOGNITION_MODEL
    else:
        raise r.fail("perception.recognition_model", f"recognizer {perception.recognizer!r} needs a model file "
                                                     "(pickfirst train recognition --method ...)")
    if not path.is_file():
        raise r.fail("perception.recognition_model", f"no model file at {path}")
    return dataclasses.replace(perception, recognition_model=str(path))


#: The models `suction = "fcn"` / `grasp = "fcn"` use when the deployment names none (docs/affordance-nets.md).
SHIPPED_AFFORDANCE_MODELS = {
    "suction": Path(__file__).resolve().parents[1] / "perception" / "models" / "suction-fcn.pt",
    "grasp": Path(__file__).resolve().parents[1] / "perception" / "models" / "grasp-fcn.pt",
}


def _affordance_models(r: _Reader, perception: PerceptionConfig) -> PerceptionConfig:
    """The model files of `suction = "fcn"` / `grasp = "fcn"`, resolved like the recognition model; they must exist."""
    device = perception.device
    if not re.fullmatch(r"cpu|cuda(:\d+)?", device):
        raise r.fail("perception.device", f"expected 'cpu', 'cuda' or 'cuda:N', got {device!r}")
    changes = {}
    for kind in ("suction", "grasp"):
        key = f"{kind}_model"
        given = getattr(perception, key)
        if getattr(perception, kind) != "fcn":
            if given:
                raise r.fail(f"perception.{key}", f"a model file, but {kind} = {getattr(perception, kind)!r} "
                                                   f"does not use one (set {kind} = \"fcn\")")
            continue
        if given:
            path = Path(given).expanduser()
            if not path.is_absolute():
                path = (r.path.parent / path).resolve()
        else:
            path = SHIPPED_AFFORDANCE_MODELS[kind]
        if not path.is_file():
            raise r.fail(f"perception.{key}", f"no model file at {path} "
                                              f"(pickfirst train affordances --kind {kind} --out FILE)")
        changes[key] = str(path)
    return dataclasses.replace(perception, **changes)


def _faults(r: _Reader, raw: dict, devices: dict[str, DeviceConfig]) -> tuple[FaultSpec, ...]:
    """`[[faults]]` tables: device, operation, error, every, at, times."""
    entries = r.get(raw, "faults", "", list, [])
    out = []
    for i, entry in enumerate(entries):
        prefix = f"faults[{i}]"
        if not isinstance(entry, dict):
            raise r.fail(prefix, f"expected a table with device, operation, error; got {entry!r}")
        r.no_extra(entry, {"device", "operation", "error", "every", "at", "times"}, prefix)
        device = r.get(entry, "device", prefix, str)
        if device not in devices:
            raise r.fail(f"{prefix}.device", f"names device {device!r}, which is not declared under [devices]")
        operation = r.get(entry, "operation", prefix, str)
        role_cls = ROLES[devices[device].role]
        if operation.startswith("_") or not callable(getattr(role_cls, operation, None)):
            raise r.fail(f"{prefix}.operation", f"{role_cls.__name__} has no operation {operation!r}")
        error = r.get(entry, "error", prefix, str, choices=tuple(FAULT_ERRORS))
        every = r.get(entry, "every", prefix, int, 0)
        at = r.get(entry, "at", prefix, list, [])
        if every < 0 or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in at):
            raise r.fail(prefix, "expected every >= 0 and at = [call numbers from 1]")
        if every == 0 and not at:
            raise r.fail(prefix, "expected every = N or at = [...]: when to fail")
        times = r.get(entry, "times", prefix, int, None, positive=True)
        out.append(FaultSpec(device, operation, error, every, tuple(at), times))
    return tuple(out)


def _settings(r: _Reader, raw: dict, section: str, cls: type) -> Any:
    """An optional section of positive numbers and switches, one key per field of `cls` (with its default)."""
    table = r.table(raw, section, "", required=False)
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("from_device")}
    r.no_extra(table, set(fields), section)
    values = {}
    for name, f in fields.items():
        if f.type in (bool, "bool"):
            values[name] = r.get(table, name, section, bool, f.default)
            continue
        if f.type in (str, "str"):
            values[name] = r.get(table, name, section, str, f.default, choices=getattr(cls, "CHOICES", {}).get(name))
            continue
        kind = float if f.type in (float, "float") else int
        zero_ok = name in getattr(cls, "MAY_BE_ZERO", ())
        values[name] = r.get(table, name, section, kind, f.default, positive=not zero_ok, non_negative=zero_ok)
    return cls(**values)


def _devices(r: _Reader, raw: dict) -> dict[str, DeviceConfig]:
    table = r.table(raw, "devices", "")
    if not table:
        raise r.fail("devices", "expected at least one device table, e.g. [devices.arm]")
    out = {}
    for name, dev in table.items():
        prefix = f"devices.{name}"
        if not isinstance(dev, dict):
            raise r.fail(prefix, f"expected a table, got {dev!r}")
        role = r.get(dev, "role", prefix, str, choices=tuple(sorted(ROLES)))
        backend = r.get(dev, "backend", prefix, str)
        try:
            cls = registry.lookup(role, backend)
        except KeyError:
            known = ", ".join(registry.available(role)) or "none registered"
            raise r.fail(f"{prefix}.backend", f"unknown backend {backend!r} for role {role!r} "
                                              f"(expected one of: {known})") from None
        except (ImportError, TypeError, AttributeError) as exc:
            raise r.fail(f"{prefix}.backend", f"backend {backend!r} cannot be loaded ({exc})") from exc
        options = r.options(dev, getattr(cls, "OPTIONS", {}), prefix, skip={"role", "backend"})
        out[name] = DeviceConfig(name, role, backend, options)
    return out


def _backend_sections(devices: dict[str, DeviceConfig]) -> dict[str, dict[str, Option]]:
    """Top-level sections owned by the backends in use (the sim backend owns [sim])."""
    sections: dict[str, dict[str, Option]] = {}
    for dev in devices.values():
        cls = registry.lookup(dev.role, dev.backend)
        sections.update(getattr(cls, "SECTIONS", {}))
    return sections


def _expect_device(r: _Reader, devices: dict[str, DeviceConfig], name: str, role: str, key: str) -> None:
    if name not in devices:
        raise r.fail(key, f"names device {name!r}, which is not declared under [devices]")
    if devices[name].role != role:
        raise r.fail(key, f"device {name!r} has role {devices[name].role!r}, expected {role!r}")


def _safety(r: _Reader, raw: dict) -> SafetyEnvelope:
    s = r.table(raw, "safety", "")
    r.no_extra(s, {"max_speed", "max_acceleration", "max_tilt_deg", "workspace", "keep_out", "protective_stop"},
               "safety")
    boxes = _boxes(r, r.get(s, "workspace", "safety", list), "safety.workspace")
    if not boxes:
        raise r.fail("safety.workspace", "expected at least one [[safety.workspace]] box")
    tilt = r.get(s, "max_tilt_deg", "safety", float, None, non_negative=True)
    if tilt is not None and tilt > 180.0:
        raise r.fail("safety.max_tilt_deg", f"expected an angle from 0 to 180 degrees, got {tilt}")
    return SafetyEnvelope(
        workspaces=boxes,
        max_speed=r.get(s, "max_speed", "safety", float, positive=True),
        max_acceleration=r.get(s, "max_acceleration", "safety", float, None, positive=True),
        keep_out=_boxes(r, r.get(s, "keep_out", "safety", list, []), "safety.keep_out"),
        max_tilt_deg=tilt,
        protective_stop=r.get(s, "protective_stop", "safety", str, "latch", choices=("latch", "auto-resume")),
    )


def _boxes(r: _Reader, entries: list, key: str) -> tuple[WorkspaceBox, ...]:
    """[[safety.workspace]] / [[safety.keep_out]]: named axis-aligned boxes of the cell frame."""
    boxes = []
    for i, box in enumerate(entries):
        prefix = f"{key}[{i}]"
        if not isinstance(box, dict):
            raise r.fail(prefix, f"expected a table with name, min, max; got {box!r}")
        r.no_extra(box, {"name", "min", "max"}, prefix)
        lo = r.vector(box, "min", prefix, 3)
        hi = r.vector(box, "max", prefix, 3)
        if not all(a < b for a, b in zip(lo, hi)):
            raise r.fail(prefix, f"expected min < max on every axis, got min={list(lo)} max={list(hi)}")
        boxes.append(WorkspaceBox(r.get(box, "name", prefix, str, f"box{i}"), lo, hi))
    return tuple(boxes)


TOOL_KEYS = {"device", "tcp", "mass", "extent", "change_at"}
MOTION_SPEEDS = ("approach_speed", "place_speed", "descend_speed", "carry_speed_jaws")  # m/s, [motion]


def _tools(r: _Reader, raw: dict, devices: dict[str, DeviceConfig]) -> tuple[ToolSpec, ...]:
    """[tools.NAME]: the tools on the arm's flange, the first active after configure."""
    table = r.table(raw, "tools", "", required=False)
    out = []
    for name, t in table.items():
        prefix = f"tools.{name}"
        if not isinstance(t, dict):
            raise r.fail(prefix, f"expected a table with device, tcp, mass, extent; got {t!r}")
        r.no_extra(t, TOOL_KEYS, prefix)
        device = r.get(t, "device", prefix, str, None)
        if device is not None:
            if device not in devices:
                raise r.fail(f"{prefix}.device", f"names device {device!r}, which is not declared under [devices]")
            if devices[device].role not in ("suction", "gripper"):
                raise r.fail(f"{prefix}.device", f"device {device!r} has role {devices[device].role!r}, "
                                                 "expected 'suction' or 'gripper' (what a tool carries)")
        tcp = r.vector(t, "tcp", prefix, 7, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
        try:
            tcp_pose = Pose.from_arrays(tcp[:3], tcp[3:])
        except ValueError as exc:
            raise r.fail(f"{prefix}.tcp", f"expected [x, y, z, qx, qy, qz, qw] with a unit quaternion ({exc})")
        extent = r.vector(t, "extent", prefix, 3, None)
        if extent is not None and not all(v > 0 for v in extent):
            raise r.fail(f"{prefix}.extent", f"expected three positive sizes [x, y, length] in metres, got {extent}")
        change_at = r.vector(t, "change_at", prefix, 3, None)
        out.append(ToolSpec(name, device, tcp_pose, r.get(t, "mass", prefix, float, 0.0, non_negative=True),
                            None if extent is None else tuple(extent), None if change_at is None else tuple(change_at)))
    carried = [spec.device for spec in out if spec.device is not None]
    for device in set(carried):
        if carried.count(device) > 1:
            raise r.fail("tools", f"device {device!r} is carried by more than one tool")
    return tuple(out)


def _locations(r: _Reader, raw: dict, devices: dict[str, DeviceConfig]) -> dict[str, LocationInfo]:
    table = r.table(raw, "locations", "")
    out = {}
    for name, loc in table.items():
        prefix = f"locations.{name}"
        if not isinstance(loc, dict):
            raise r.fail(prefix, f"expected a table, got {loc!r}")
        r.no_extra(loc, {"kind", "center", "size", "wall_height", "cameras", "scale"}, prefix)
        cams = r.names(loc, "cameras", prefix, [])
        for cam in cams:
            _expect_device(r, devices, cam, "camera", f"{prefix}.cameras")
        scale = r.get(loc, "scale", prefix, str, None)
        if scale is not None:
            _expect_device(r, devices, scale, "scale", f"{prefix}.scale")
        out[name] = LocationInfo(
            name=name,
            kind=r.get(loc, "kind", prefix, str, choices=("source", "storage", "box")),
            center=r.vector(loc, "center", prefix, 3),
            size=r.vector(loc, "size", prefix, 2, positive=True),
            wall_height=r.get(loc, "wall_height", prefix, float, positive=True),
            cameras=cams,
            scale=scale,
        )
    sources = [n for n, l in out.items() if l.kind == "source"]
    if len(sources) != 1:
        raise r.fail("locations", f"expected exactly one location with kind = 'source', found {len(sources)}")
    if not any(l.kind == "storage" for l in out.values()):
        raise r.fail("locations", "expected at least one location with kind = 'storage'")
    if not out[sources[0]].cameras:
        raise r.fail(f"locations.{sources[0]}.cameras", "expected at least one camera over the source")
    return out
