"""The serial, CAN and camera backends validate in a deployment file and build from its options."""
from __future__ import annotations

import tomllib
from pathlib import Path

from executive.config import parse_deployment
from hal import registry
from hal.registry import BackendContext
from hal.safety import SafetyEnvelope

ROOT = Path(__file__).resolve().parents[3]

DEVICES = {
    "jaws": {"role": "gripper", "backend": "robotiq", "port": "socket://127.0.0.1:5020", "model": "2f-140",
             "timeout": 1},
    "cup": {"role": "suction", "backend": "epick", "port": "/dev/ttyUSB0", "max_vacuum_kpa": 70},
    "tote_mt": {"role": "scale", "backend": "mtsics", "port": "socket://127.0.0.1:5021", "command": "S"},
    "bin_can": {"role": "scale", "backend": "canopen", "interface": "virtual", "channel": "cell", "node_id": 6},
    "replay": {"role": "camera", "backend": "replay", "folder": "../shared/data/arc2017/two-view-bin",
               "stem": ["input-0", "input-1"]},
    "rs": {"role": "camera", "backend": "realsense", "serial": "123", "align": False,
           "pose": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]},
}


def test_options_validate_and_build():
    raw = tomllib.loads((ROOT / "deployments" / "sim.toml").read_text())
    raw["devices"].update(DEVICES)
    deployment = parse_deployment(raw, Path("lab.toml"))
    ctx = BackendContext(locations={}, safety=SafetyEnvelope())
    for name in DEVICES:
        dev = deployment.devices[name]
        cls = registry.lookup(dev.role, dev.backend)
        device = cls.from_config(name, dev.options, ctx)
        assert device.name == name and device.role == dev.role
    assert deployment.devices["jaws"].options["slave"] == 9
    assert deployment.devices["bin_can"].options["period"] == 0.02
