"""`[emulation]`: emulators started before the drivers, pointed at, and stopped with the cell."""
from __future__ import annotations

import socket
from pathlib import Path

import pytest

from executive.cell_builder import build_cell
from executive.config import ConfigError, load_deployment
from hal.backends import emulation

ROOT = Path(__file__).resolve().parents[3]
EMULATED = ROOT / "deployments" / "emulated.toml"


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def write(tmp_path, text: str) -> Path:
    path = tmp_path / "cell.toml"
    path.write_text(text)
    return path


def test_emulators_start_with_the_cell_and_stop_with_it():
    cell = build_cell(load_deployment(EMULATED), {"objects": 1, "seed": 1})
    try:
        running = emulation.running(cell.context)
        assert set(running) == {"arm", "suction", "gripper", "tote_scale", "bin_a_scale", "bin_b_scale"}
        arm = cell.devices["arm"]
        assert arm.port == running["arm"].port != 5000 and arm.host == "127.0.0.1"
        cell.start()
        assert arm.pose().position == pytest.approx((0.6, 0.0, 0.55))
    finally:
        cell.close()
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", running["arm"].port), timeout=0.5).close()


def test_fixed_ports_bind_the_drivers_own_port(tmp_path):
    port, logger_port = free_port(), free_port()
    text = EMULATED.read_text().replace('devices = ["arm", "suction", "gripper", "tote_scale", "bin_a_scale", '
                                        '"bin_b_scale"]', 'devices = ["arm"]')
    text = text.replace('ports = "ephemeral"', 'ports = "fixed"').replace("port = 5000", f"port = {port}")
    text = text.replace("logger_port = 5001", f"logger_port = {logger_port}")
    cell = build_cell(load_deployment(write(tmp_path, text)), {"objects": 1})
    try:
        assert set(emulation.running(cell.context)) == {"arm"}
        assert cell.devices["arm"].port == port and cell.devices["arm"].logger_port == logger_port
        cell.devices["arm"].configure()
        cell.devices["arm"].activate()
        assert cell.devices["arm"].pose().position[2] == pytest.approx(0.55)
    finally:
        cell.close()


@pytest.mark.parametrize("old, new, key, expected", [
    ('ports = "ephemeral"', 'ports = "random"', "emulation.ports", "expected 'ephemeral' or 'fixed'"),
    ('devices = ["arm", ', 'devices = ["nope", ', "emulation.devices", "names device 'nope'"),
    ('devices = ["arm", ', 'devices = ["tote_cam_0", "arm", ', "emulation.devices",
     "device 'tote_cam_0' (camera.sim) has no emulator"),
    ('host = "127.0.0.1"  ', 'host = "10.0.0.2"  ', "devices.arm.host", "needs a loopback host"),
])
def test_bad_emulation_sections_are_config_errors(tmp_path, old, new, key, expected):
    text = EMULATED.read_text()
    assert old in text
    text = text.replace(old, new)
    if key == "devices.arm.host":
        text = text.replace('ports = "ephemeral"', 'ports = "fixed"')
    with pytest.raises(ConfigError) as info:
        build_cell(load_deployment(write(tmp_path, text)), {"objects": 1})
    assert info.value.key == key and expected in info.value.expected
