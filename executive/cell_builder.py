"""Deployment -> Cell: instantiate each device from its registered backend."""
from __future__ import annotations

from typing import Any

from executive.config import Deployment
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
    )
    devices = {}
    for name, dev in deployment.devices.items():
        cls = registry.lookup(dev.role, dev.backend)
        devices[name] = cls.from_config(name, dict(dev.options), context)
    station = RecognitionStationInfo(deployment.present_point, deployment.recognition_cameras)
    return Cell(devices, deployment.locations, station, context)
