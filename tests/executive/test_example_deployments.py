"""Every deployment file shipped in deployments/ loads: the examples a user copies must be valid."""
from pathlib import Path

import pytest

from executive.config import load_deployment

DEPLOYMENTS = sorted((Path(__file__).resolve().parents[2] / "deployments").glob("*.toml"))


def test_there_are_deployments_to_check():
    assert {p.name for p in DEPLOYMENTS} >= {"sim.toml", "emulated.toml", "arc-cell.example.toml"}


@pytest.mark.parametrize("path", DEPLOYMENTS, ids=lambda p: p.name)
def test_shipped_deployment_loads(path):
    dep = load_deployment(path)
    assert dep.devices and dep.locations
