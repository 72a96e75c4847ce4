"""`[emulation]`: run the real drivers against protocol emulators on the pybullet cell.

A deployment with an `[emulation]` section keeps its real backends (`abb`, ...) and
their options as a lab would write them; before any device is created, the cell
builder calls `prepare`, which starts an emulator per emulated device on the
deployment's shared `SimWorld` (the one the `sim` cameras, catalog and ground truth
use) and points the driver at it. The emulators stop when the cell closes (they are
shared resources of the `BackendContext`, closed before the world).

    [emulation]
    devices = ["arm", "suction"]   # default: every device whose backend has an emulator
    ports = "ephemeral"            # bind free loopback ports and point the drivers at them,
                                   # or "fixed": bind the drivers' own host/port (loopback only)

Emulators per backend (EMULATORS): arm.abb -> sim.devices.abb_server (TCP, RAPID
sockets), suction.epick / gripper.robotiq -> Modbus RTU over socket://, scale.mtsics ->
MT-SICS over socket://, scale.canopen -> a python-can virtual bus of its own (or the
driver's channel with ports = "fixed"). A scale's emulator weighs the location whose
`scale` names it. Emulators bind 127.0.0.1 only. All of them share the world's one
lock (`sim.devices.sim_models.world_lock`); see sim/devices/abb_server.py on threads.
Other backends add theirs with `register_emulator(role, backend, starter)`.

The section is accepted in a deployment that uses a backend declaring it in SECTIONS
(`abb` does); the cell builder runs `prepare` only if the file has the section.
"""
from __future__ import annotations

import itertools
import threading
from typing import Any, Callable

from hal.errors import DeviceFault
from hal.registry import BackendContext, Option

EMULATION_SECTION: dict[str, Option] = {
    "devices": Option(list, [], "device names to emulate (default: every device whose backend has an emulator)"),
    "ports": Option(str, "ephemeral", "'ephemeral' (free loopback ports) or 'fixed' (the drivers' own ports)"),
    "logger_period": Option((int, float), 0.1, "seconds between records of the ABB logger stream"),
}

WORLD_LOCK_KEY = "sim.world.lock"
ROLES_KEY = "emulation.roles"  # device name -> role, for the starters that need the deployment's roles
RUNNING_KEY = "emulation.running"
LOOPBACK = {"127.0.0.1", "localhost"}

# starter(name, options, context, section, lock) -> (emulator, option overrides)
Starter = Callable[[str, dict[str, Any], BackendContext, dict[str, Any], threading.RLock], tuple[Any, dict[str, Any]]]


def _start_abb(name: str, options: dict[str, Any], context: BackendContext, section: dict[str, Any],
               lock: threading.RLock) -> tuple[Any, dict[str, Any]]:
    from hal.backends.sim import shared_world
    from sim.devices.abb_server import AbbServerEmulator

    fixed = section.get("ports", "ephemeral") == "fixed"
    host = "127.0.0.1"
    port, logger_port = 0, 0
    if fixed:
        if options.get("host") not in LOOPBACK:
            raise ValueError(f"devices.{name}.host: ports = 'fixed' needs a loopback host (127.0.0.1), "
                             f"got {options.get('host')!r}")
        port, logger_port = int(options.get("port", 5000)), int(options.get("logger_port", 5001))
    stop_port = int(options.get("stop_port", 0) or 0)
    emulator = AbbServerEmulator(shared_world(context), lock, host, port,
                                 logger_port if (logger_port or not fixed) else None,
                                 float(section.get("logger_period", 0.1)), name=f"{name}-emulator",
                                 stop_port=(stop_port if fixed else 0) if stop_port else None,
                                 tools=_sim_tools(context))
    emulator.start()
    overrides: dict[str, Any] = {"host": host, "port": emulator.port}
    if options.get("logger_port", 5001):
        overrides["logger_port"] = emulator.logger_port
    if stop_port:
        overrides["stop_port"] = emulator.stop_port
    return emulator, overrides


def _sim_tools(context: BackendContext) -> dict[str, list[float]]:
    """The world's tools ("suction", "gripper") by the TCP the deployment declares for the tool
    carrying the cell's suction cup or jaws: a set tool to that TCP changes the world's tool."""
    roles = context.shared(ROLES_KEY, dict)
    out = {}
    for spec in context.tools:
        role = roles.get(spec.device) if spec.device is not None else None
        sim_name = role if role in ("suction", "gripper") else spec.name
        if sim_name in ("suction", "gripper"):
            out[sim_name] = [*spec.tcp.position, *spec.tcp.orientation]
    return out


def _scale_location(name: str, context: BackendContext) -> str:
    for loc in context.locations.values():
        if loc.scale == name:
            return loc.name
    raise ValueError(f"emulation.devices: scale {name!r} is under no location (set locations.<bin>.scale)")


def _serial_url(name: str, options: dict[str, Any], fixed: bool) -> tuple[str, int]:
    if not fixed:
        return "127.0.0.1", 0
    url = str(options.get("port", ""))
    host, _, port = url.removeprefix("socket://").partition(":")
    if not url.startswith("socket://") or host not in LOOPBACK or not port.isdigit():
        raise ValueError(f"devices.{name}.port: ports = 'fixed' needs socket://127.0.0.1:PORT, got {url!r}")
    return "127.0.0.1", int(port)


def _start_epick(name: str, options: dict[str, Any], context: BackendContext, section: dict[str, Any],
                 lock: threading.RLock) -> tuple[Any, dict[str, Any]]:
    from hal.backends.sim import shared_world
    from sim.devices.epick_emulator import EPickEmulator
    from sim.devices.sim_models import SimSuctionModel

    host, port = _serial_url(name, options, section.get("ports") == "fixed")
    emu = EPickEmulator(SimSuctionModel(shared_world(context)), slave=int(options.get("slave", 9)),
                        host=host, port=port).start()
    return emu, {"port": emu.url}


def _start_robotiq(name: str, options: dict[str, Any], context: BackendContext, section: dict[str, Any],
                   lock: threading.RLock) -> tuple[Any, dict[str, Any]]:
    from hal.backends.sim import shared_world
    from sim.devices.robotiq_gripper_emulator import RobotiqGripperEmulator
    from sim.devices.sim_models import SimGripperModel

    host, port = _serial_url(name, options, section.get("ports") == "fixed")
    kw = {k: options[k] for k in ("max_width", "open_position", "closed_position") if options.get(k) is not None}
    emu = RobotiqGripperEmulator(SimGripperModel(shared_world(context)), slave=int(options.get("slave", 9)),
                                 host=host, port=port, **kw).start()
    return emu, {"port": emu.url}


def _start_mtsics(name: str, options: dict[str, Any], context: BackendContext, section: dict[str, Any],
                  lock: threading.RLock) -> tuple[Any, dict[str, Any]]:
    from hal.backends.sim import shared_world
    from sim.devices.mtsics_emulator import MTSICSEmulator
    from sim.devices.sim_models import SimScaleModel

    location = _scale_location(name, context)
    host, port = _serial_url(name, options, section.get("ports") == "fixed")
    emu = MTSICSEmulator(SimScaleModel(shared_world(context), location), host=host, port=port).start()
    return emu, {"port": emu.url}


def _start_canopen(name: str, options: dict[str, Any], context: BackendContext, section: dict[str, Any],
                   lock: threading.RLock) -> tuple[Any, dict[str, Any]]:
    from hal.backends.sim import shared_world
    from sim.devices.canopen_scale_emulator import CANopenScaleEmulator
    from sim.devices.sim_models import SimScaleModel

    location = _scale_location(name, context)
    if section.get("ports") == "fixed":
        if options.get("interface") != "virtual":
            raise ValueError(f"devices.{name}.interface: ports = 'fixed' needs interface = 'virtual'")
        channel = str(options["channel"])
    else:  # a virtual bus of its own: parallel runs never share one
        channel = f"pickfirst-emulation-{id(context):x}-{next(_channels)}-{name}"
    emu = CANopenScaleEmulator(SimScaleModel(shared_world(context), location), channel=channel,
                               interface="virtual", node_id=int(options.get("node_id", 5)),
                               period=float(options.get("period", 0.02))).start()
    return emu, {"interface": "virtual", "channel": channel}


_channels = itertools.count()


EMULATORS: dict[tuple[str, str], Starter] = {
    ("arm", "abb"): _start_abb,
    ("suction", "epick"): _start_epick,
    ("gripper", "robotiq"): _start_robotiq,
    ("scale", "mtsics"): _start_mtsics,
    ("scale", "canopen"): _start_canopen,
}


def register_emulator(role: str, backend: str, starter: Starter) -> None:
    EMULATORS[(role, backend)] = starter


def _world_lock(context: BackendContext) -> threading.RLock:
    """The world's one lock, shared with the serial/CAN emulators' models (sim.devices.sim_models)."""
    from hal.backends.sim import shared_world
    try:
        from sim.devices.sim_models import world_lock
    except ImportError:  # pragma: no cover - sim_models absent
        return context.shared(WORLD_LOCK_KEY, threading.RLock)
    return world_lock(shared_world(context))


def running(context: BackendContext) -> dict[str, Any]:
    """The emulators started for this context, by device name."""
    return context.shared(RUNNING_KEY, dict)


def prepare(context: BackendContext, devices: dict[str, tuple[str, str, dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    """Start the emulators of `[emulation]`; returns the drivers' option overrides.

    Raises ValueError for a section that names what cannot be emulated, and
    DeviceFault (naming the device) when an emulator cannot start."""
    section = dict(context.sections.get("emulation", {}))
    ports = section.get("ports", "ephemeral")
    if ports not in ("ephemeral", "fixed"):
        raise ValueError(f"emulation.ports: expected 'ephemeral' or 'fixed', got {ports!r}")
    names = list(section.get("devices") or [n for n, (r, b, _) in devices.items() if (r, b) in EMULATORS])
    for n in names:
        if n not in devices:
            raise ValueError(f"emulation.devices: names device {n!r}, which is not declared under [devices]")
        role, backend, _ = devices[n]
        if (role, backend) not in EMULATORS:
            known = ", ".join(f"{r}.{b}" for r, b in sorted(EMULATORS))
            raise ValueError(f"emulation.devices: device {n!r} ({role}.{backend}) has no emulator "
                             f"(there are: {known})")
    context.shared(ROLES_KEY, dict).update({n: role for n, (role, _, _) in devices.items()})
    lock = _world_lock(context)
    table = running(context)
    overrides: dict[str, dict[str, Any]] = {}
    for n in names:
        role, backend, options = devices[n]
        try:
            emulator, changed = EMULATORS[(role, backend)](n, dict(options), context, section, lock)
        except ValueError:
            raise
        except Exception as exc:  # OSError (port in use), can.CanError, ...
            raise DeviceFault(n, "emulation", f"cannot start the {backend} emulator: {exc}") from exc
        context.shared(f"emulation.{n}", lambda e=emulator: e, close=lambda e: e.stop())
        table[n] = emulator
        overrides[n] = changed
    return overrides
