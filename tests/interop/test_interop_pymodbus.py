"""Held-out check: pymodbus, a third-party Modbus master, against the Robotiq 2F and EPick emulators.

pymodbus's RTU framer over a raw TCP socket (what pyserial's socket:// is) reads and writes
the registers the manuals list, uses FC23 as the 2F manual's 4.7.4 example does, and gets
exception 01 (illegal function) for what the devices do not implement, decoded by a
Modbus stack that shares no code with ours. Skipped where pymodbus is not installed
(it is pinned in pyproject's `dev` extra).
"""
from __future__ import annotations

import time

import pytest

pytest.importorskip("pymodbus", minversion="3.10",
                    reason="pymodbus >= 3.10 not installed (pip install -e '.[dev]' pins it)")

from pymodbus import FramerType  # noqa: E402
from pymodbus.client import ModbusTcpClient  # noqa: E402
from pymodbus.pdu import ExceptionResponse  # noqa: E402

from sim.devices.epick_emulator import EPickEmulator, FixedSurface  # noqa: E402
from sim.devices.robotiq_gripper_emulator import FreeFingers, RobotiqGripperEmulator  # noqa: E402

SLAVE = 9


class Master:
    """A pymodbus RTU master on the emulator's port, keeping the raw frames it received."""

    def __init__(self, em) -> None:
        self.received: list[bytes] = []
        self.client = ModbusTcpClient(em.host, port=em.port, framer=FramerType.RTU, timeout=1.0, retries=0,
                                      trace_packet=self._trace)
        assert self.client.connect(), "pymodbus could not connect to the emulator"

    def _trace(self, sending: bool, data: bytes) -> bytes:
        if not sending:
            self.received.append(bytes(data))
        return data

    def status(self, count: int = 3) -> list[int]:
        r = self.client.read_input_registers(2000, count=count, device_id=SLAVE)
        assert not r.isError(), r
        return r.registers

    def wait_status(self, pred, timeout: float = 2.0) -> list[int]:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            regs = self.status()
            if pred(regs):
                return regs
            time.sleep(0.01)
        raise AssertionError(f"status never matched; last {regs}")


@pytest.fixture(params=["2F", "EPick"])
def device(request):
    if request.param == "2F":
        em = RobotiqGripperEmulator(FreeFingers(object_width=0.03), activation_s=0.05, motion_s=0.05)
    else:
        em = EPickEmulator(FixedSurface(seals=True, vacuum_kpa=58.0), activation_s=0.02)
    em.start()
    master = Master(em)
    yield request.param, em, master
    master.client.close()
    em.stop()


def gsta(regs: list[int]) -> int:
    return (regs[0] >> 8) >> 4 & 0x03


def test_activation_with_fc16_and_status_with_fc04_and_fc03(device):
    name, em, m = device
    assert not m.client.write_registers(1000, [0x0000, 0, 0], device_id=SLAVE).isError()
    assert not m.client.write_registers(1000, [0x0100, 0, 0], device_id=SLAVE).isError()  # rACT
    regs = m.wait_status(lambda r: gsta(r) == 3)  # activation completed
    fc03 = m.client.read_holding_registers(2000, count=3, device_id=SLAVE)
    assert not fc03.isError() and fc03.registers[0] == regs[0]
    outputs = m.client.read_holding_registers(1000, count=3, device_id=SLAVE)  # FC03 reads the outputs back
    assert outputs.registers == [0x0100, 0, 0]


def test_fc23_as_in_the_manual(device):
    name, em, m = device
    m.client.write_registers(1000, [0x0100, 0, 0], device_id=SLAVE)
    m.wait_status(lambda r: gsta(r) == 3)
    r = m.client.readwrite_registers(read_address=2000, read_count=2, write_address=1001,
                                     values=[0x00E6, 0x3CC8], device_id=SLAVE)
    assert not r.isError(), r
    assert r.registers[1] & 0xFF == 0xE6  # gPR echoes the request written in the same transaction
    assert m.client.read_holding_registers(1000, count=3, device_id=SLAVE).registers == [0x0100, 0x00E6, 0x3CC8]


def test_a_grip_reported_by_the_status_registers(device):
    name, em, m = device
    m.client.write_registers(1000, [0x0100, 0, 0], device_id=SLAVE)
    m.wait_status(lambda r: gsta(r) == 3)
    if name == "2F":
        m.client.write_registers(1000, [0x0900, 0x00FF, 0xFFFF], device_id=SLAVE)  # close, full speed and force
        regs = m.wait_status(lambda r: (r[0] >> 8) >> 6 != 0)
        assert (regs[0] >> 8) >> 6 == 2  # gOBJ 2: stopped on the object while closing
    else:
        m.client.write_registers(1000, [0x0900, 0x0028, 0x0A5A], device_id=SLAVE)  # grip, 60 kPa
        regs = m.wait_status(lambda r: (r[0] >> 8) >> 6 != 0)
        assert (regs[0] >> 8) >> 6 == 1 and regs[2] >> 8 == 100 - 58  # object detected; gPO 42 kPa


@pytest.mark.parametrize("call, function", [
    (lambda c: c.read_coils(0, count=1, device_id=SLAVE), 0x01),
    (lambda c: c.read_discrete_inputs(0, count=1, device_id=SLAVE), 0x02),
    (lambda c: c.write_coil(0, True, device_id=SLAVE), 0x05),
    (lambda c: c.write_register(1000, 1, device_id=SLAVE), 0x06),
    (lambda c: c.report_device_id(device_id=SLAVE), 0x11),
    (lambda c: c.mask_write_register(address=1000, and_mask=0xFFFF, or_mask=0, device_id=SLAVE), 0x16),
    (lambda c: c.read_device_information(device_id=SLAVE), 0x2B),
])
def test_unsupported_function_codes_get_exception_01(device, call, function):
    name, em, m = device
    r = call(m.client)
    assert isinstance(r, ExceptionResponse), r
    assert (r.function_code, r.exception_code) == (function | 0x80, 0x01)
    assert m.received[-1][:3] == bytes([SLAVE, function | 0x80, 0x01]) and len(m.received[-1]) == 5
    assert m.status()  # the slave goes on answering


def test_illegal_data_address(device):
    name, em, m = device
    r = m.client.read_input_registers(0, count=1, device_id=SLAVE)
    assert isinstance(r, ExceptionResponse) and r.exception_code == 0x02
    r = m.client.write_registers(2000, [1], device_id=SLAVE)  # the inputs are not writable
    assert isinstance(r, ExceptionResponse) and r.exception_code == 0x02
