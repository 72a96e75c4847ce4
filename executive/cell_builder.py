"""Deployment -> Cell: instantiate each device from its registered backend.

Top-level sections that have a hook in `hal.registry.SECTION_HOOKS` run first, before any
device exists: `[emulation]` starts the protocol emulators on the pybullet cell and
points the real drivers at them, so the drivers find a controller when they configure.
"""
from __future__ import annotations

from typing import Any

from executive.config import ConfigError, Deployment
from hal import registry
from hal.cell import Cell, RecognitionStationInfo
from hal.registry import BackendContext


def build_cell(deployment: Deployment, overrides: dict[str, Any] | None = None) -> Cell:
    """Create (not start) every device of the deployment. `overrides` reach backend
    sections, e.g. {"seed": 3, "objects": 5} for the sim backend."""
    context = BackendContext(
        locations=deployment.locations,
        safety=deployment.safety,
        sections=deployment.sections,
        overrides=dict(overrides or {}),
        tools=deployment.tools,
    )
    try:
        option_overrides = _run_section_hooks(deployment, context)
        devices = {}
        for name, dev in deployment.devices.items():
            cls = registry.lookup(dev.role, dev.backend)
            devices[name] = cls.from_config(name, {**dev.options, **option_overrides.get(name, {})}, context)
            if dev.role == "arm" and deployment.tools:
                _declare_tools(deployment, devices[name])
    except BaseException:
        context.close_shared()  # stop any emulator already started
        raise
    station = RecognitionStationInfo(deployment.present_point, deployment.recognition_cameras)
    return Cell(devices, deployment.locations, station, context)


def _declare_tools(deployment: Deployment, arm) -> None:
    """Give the arm the deployment's tools; a backend that cannot carry one says so as a config error."""
    try:
        arm.declare_tools(deployment.tools)
    except ValueError as exc:
        raise ConfigError(deployment.path, "tools", str(exc)) from exc


def _run_section_hooks(deployment: Deployment, context: BackendContext) -> dict[str, dict[str, Any]]:
    devices = {n: (d.role, d.backend, dict(d.options)) for n, d in deployment.devices.items()}
    out: dict[str, dict[str, Any]] = {}
    for section in list(deployment.sections):
        hook = registry.section_hook(section)
        if hook is None or section not in deployment.raw:  # only a section the file really has
            continue
        try:
            changed = hook(context, devices)
        except ValueError as exc:
            key, _, expected = str(exc).partition(": ")
            raise ConfigError(deployment.path, key if expected else section, expected or str(exc)) from exc
        for name, opts in changed.items():
            out.setdefault(name, {}).update(opts)
    return out
