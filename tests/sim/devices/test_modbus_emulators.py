"""The Robotiq 2F and EPick emulators on raw sockets: the manual's frames in, its frames out."""
from __future__ import annotations

import socket
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.devices.epick_emulator import EPickEmulator, FixedSurface
from sim.devices.modbus_server import Faults, with_crc
from sim.devices.robotiq_gripper_emulator import FreeFingers, RobotiqGripperEmulator

H = bytes.fromhex


class Line:
    """A raw TCP client: what pyserial's socket:// sends and receives."""

    def __init__(self, url: str) -> None:
        host, port = url.removeprefix("socket://").split(":")
        self.sock = socket.create_connection((host, int(port)), timeout=1.0)

    def ask(self, hexframe: str | bytes, n: int) -> bytes:
        self.sock.sendall(H(hexframe) if isinstance(hexframe, str) else hexframe)
        out = b""
        while len(out) < n:
            chunk = self.sock.recv(n - len(out))
            if not chunk:
                break
            out += chunk
        return out

    def silent(self, hexframe: str, wait: float = 0.15) -> bool:
        self.sock.sendall(H(hexframe))
        self.sock.settimeout(wait)
        try:
            return self.sock.recv(64) == b""
        except TimeoutError:
            return True
        finally:
            self.sock.settimeout(1.0)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def gripper():
    em = RobotiqGripperEmulator(FreeFingers(object_width=0.03), activation_s=0.3, motion_s=0.3).start()
    line = Line(em.url)
    yield em, line
    line.close()
    em.stop()


def test_the_manual_activation_dialogue_byte_for_byte(gripper):
    em, line = gripper
    assert line.ask("09 10 03 E8 00 03 06 00 00 00 00 00 00 73 30", 8) == H("09 10 03 E8 00 03 01 30")
    assert line.ask("09 10 03 E8 00 03 06 01 00 00 00 00 00 72 E1", 8) == H("09 10 03 E8 00 03 01 30")
    assert line.ask("09 04 07 D0 00 01 30 0F", 7) == H("09 04 02 11 00 54 A1")  # activation in progress
    time.sleep(0.35)
    assert line.ask("09 04 07 D0 00 01 30 0F", 7) == H("09 04 02 31 00 4D 61")  # activation completed
    assert line.ask("09 03 07 D0 00 01 85 CF", 7) == H("09 03 02 31 00 4C 15")  # FC03 reads the same


def test_close_on_an_object_then_open_completed(gripper):
    em, line = gripper
    line.ask("09 10 03 E8 00 03 06 01 00 00 00 00 00 72 E1", 8)
    time.sleep(0.35)
    assert line.ask("09 10 03 E8 00 03 06 09 00 00 FF FF FF 42 29", 8) == H("09 10 03 E8 00 03 01 30")
    moving = line.ask("09 04 07 D0 00 03 B1 CE", 11)
    assert moving[3] == 0x39 and moving[6] == 0xFF  # gOBJ 0: in motion; echo 0xFF
    time.sleep(0.35)
    done = line.ask("09 04 07 D0 00 03 B1 CE", 11)
    assert done[3] == 0xB9 and done[5:7] == H("00 FF")  # gOBJ 2: stopped on contact while closing
    assert em.width_of(done[7]) == pytest.approx(0.03, abs=0.0004)
    line.ask("09 10 03 E8 00 03 06 09 00 00 00 FF FF 72 19", 8)
    time.sleep(0.35)
    assert line.ask("09 04 07 D0 00 03 B1 CE", 11) == with_crc(H("09 04 06 F9 00 00 00 00 00"))


def test_bad_crc_and_other_slaves_get_silence_unknown_registers_an_exception(gripper):
    em, line = gripper
    assert line.silent("09 04 07 D0 00 01 30 0E")  # CRC off by one bit
    assert line.silent(with_crc(H("0A 04 07 D0 00 01")).hex())  # slave 10
    assert line.ask(with_crc(H("09 04 00 00 00 01")), 5) == with_crc(H("09 84 02"))


def test_goto_before_activation_reports_action_delayed(gripper):
    em, line = gripper
    line.ask("09 10 03 E8 00 03 06 09 00 00 FF FF FF 42 29", 8)  # rACT and rGTO at once
    status = line.ask("09 04 07 D0 00 03 B1 CE", 11)
    assert status[5] == 0x05  # gFLT: action delayed, activation must complete
    time.sleep(0.35)
    status = line.ask("09 04 07 D0 00 03 B1 CE", 11)
    assert status[5] == 0x00 and status[3] >> 4 & 3 == 3


@pytest.mark.parametrize("kind", ["garbage", "bad_crc", "truncate"])
def test_link_faults_change_the_answer(gripper, kind):
    em, line = gripper
    good = line.ask("09 04 07 D0 00 01 30 0F", 7)
    em.faults.inject(kind)
    n = {"garbage": 7 + len(em.faults.garbage), "bad_crc": 7, "truncate": 3}[kind]
    bad = line.ask("09 04 07 D0 00 01 30 0F", n)
    assert bad != good
    assert line.ask("09 04 07 D0 00 01 30 0F", 7) == good  # once only


def test_delay_and_disconnect(gripper):
    em, line = gripper
    em.faults.delay_s = 0.2
    t0 = time.monotonic()
    line.ask("09 04 07 D0 00 01 30 0F", 7)
    assert time.monotonic() - t0 >= 0.2
    em.faults.delay_s = 0.0
    em.faults.inject("disconnect")
    assert line.ask("09 04 07 D0 00 01 30 0F", 7) == b""  # closed after the request
    again = Line(em.url)
    assert len(again.ask("09 04 07 D0 00 01 30 0F", 7)) == 7  # a new connection is served
    again.close()


def test_fault_kinds_are_checked():
    with pytest.raises(ValueError, match="unknown fault"):
        Faults().inject("gremlins")


def test_epick_grip_and_release_registers():
    em = EPickEmulator(FixedSurface(seals=True, vacuum_kpa=58.0), activation_s=0.0).start()
    line = Line(em.url)
    try:
        line.ask(with_crc(H("09 10 03 E8 00 03 06 01 00 00 64 00 00")), 8)  # activate, rPR 100
        assert line.ask(with_crc(H("09 10 03 E8 00 03 06 09 00 00 28 0A 5A")), 8)[1] == 0x10  # grip, 60 kPa
        status = line.ask("09 04 07 D0 00 03 B1 CE", 11)[3:9]
        assert status[0] >> 6 == 1 and status[0] >> 4 & 3 == 3  # object detected (min vacuum), operational
        assert status[1] == 1 and status[3] == 0x28 and status[4] == 100 - 58  # gripping; gPO = 42 kPa
        line.ask(with_crc(H("09 10 03 E8 00 03 06 09 00 00 FF 0A 5A")), 8)  # active release
        status = line.ask("09 04 07 D0 00 03 B1 CE", 11)[3:9]
        assert status[1] == 3 and status[4] == 100  # active releasing, atmosphere
    finally:
        line.close()
        em.stop()


def test_epick_porous_fault():
    em = EPickEmulator(FixedSurface(seals=False, leak_kpa=8.0), activation_s=0.0).start()
    line = Line(em.url)
    try:
        line.ask(with_crc(H("09 10 03 E8 00 03 06 01 00 00 64 00 00")), 8)
        line.ask(with_crc(H("09 10 03 E8 00 03 06 09 00 00 28 0A 5A")), 8)
        status = line.ask("09 04 07 D0 00 03 B1 CE", 11)[3:9]
        assert status[0] >> 6 == 3 and status[2] == 0x03  # no object; porous material detected
    finally:
        line.close()
        em.stop()


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=40))
def test_the_emulators_take_any_bytes(data):
    for em in (RobotiqGripperEmulator(), EPickEmulator()):
        buf = bytearray(data)
        for _ in range(10):
            req = em.take_request(buf)
            if req is None:
                break
            em.respond(req)
        em.respond(with_crc(data[:6].ljust(6, b"\x00")))
