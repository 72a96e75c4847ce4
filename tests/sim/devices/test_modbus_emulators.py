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


# -- as strict as the devices: function codes, quantities, addresses (issue #15) ------------------


@pytest.fixture(params=["2F", "EPick"])
def slave(request):
    """Each Robotiq register slave on a raw line, in reset (nothing activated)."""
    em = RobotiqGripperEmulator() if request.param == "2F" else EPickEmulator(activation_s=0.0)
    em.start()
    line = Line(em.url)
    yield em, line
    line.close()
    em.stop()


@pytest.mark.parametrize("request_hex, answer_hex", [
    ("09 01 00 00 00 01", "09 81 01 00 52"),  # FC01 read coils
    ("09 02 00 00 00 01", "09 82 01 00 A2"),  # FC02 read discrete inputs
    ("09 05 00 00 FF 00", "09 85 01 02 92"),  # FC05 write single coil
    ("09 06 03 E8 00 01", "09 86 01 02 62"),  # FC06 write single register: not in the manual's 4.7
    ("09 0F 00 00 00 08 01 FF", "09 8F 01 04 32"),  # FC15 write multiple coils
    ("09 08 00 00 12 34", "09 88 01 06 02"),  # FC08 diagnostics
    ("09 2B 0E 01 00", "09 AB 01 1F 32"),  # FC43/14 read device identification
])
def test_unimplemented_function_codes_get_exception_01_with_its_crc(slave, request_hex, answer_hex):
    em, line = slave
    assert line.ask(with_crc(H(request_hex)), 5) == H(answer_hex)
    assert line.ask("09 04 07 D0 00 01 30 0F", 7)[:3] == H("09 04 02")  # and the next request is served


def test_a_function_code_of_unknown_length_is_answered_once_the_line_is_quiet(slave):
    em, line = slave
    t0 = time.monotonic()
    assert line.ask(with_crc(H("09 41 12 34 56")), 5) == H("09 C1 01 31 92")  # user-defined FC65
    assert time.monotonic() - t0 >= em.QUIET_S * 0.9  # the frame ended at the gap, not before
    assert line.ask("09 04 07 D0 00 01 30 0F", 7)[:3] == H("09 04 02")


def test_a_partial_frame_is_dropped_at_the_gap_and_the_line_resynchronises(slave):
    em, line = slave
    assert line.silent("09 04 07", wait=3 * em.QUIET_S)  # 3 bytes, then nothing: noise
    assert line.silent("09 10 03 E8 00 03 06 01", wait=3 * em.QUIET_S)  # a write cut short: CRC fails
    assert line.ask("09 04 07 D0 00 01 30 0F", 7)[:3] == H("09 04 02")
    assert em.output[0] == 0  # the cut write changed nothing


def test_fc23_the_manuals_read_write_example(gripper):
    em, line = gripper
    # 2F-85 manual 4.7.4: write 0x00E6, 0x3CC8 to 1001-1002, read 2000-2001 (the CRC is the manual's)
    answer = line.ask("09 17 07 D0 00 02 03 E9 00 02 04 00 E6 3C C8 2D 0C", 9)
    assert answer == H("09 17 04 00 00 00 E6 F1 6D")  # written first: gPR echoes 0xE6 in the same answer
    assert line.ask(with_crc(H("09 03 03 E8 00 03")), 11) == H("09 03 06 00 00 00 E6 3C C8 B7 D4")


def test_fc23_refused_changes_nothing(gripper):
    em, line = gripper
    bad_read = with_crc(H("09 17 00 00 00 02 03 E9 00 02 04 00 E6 3C C8"))  # read from 0: no such register
    assert line.ask(bad_read, 5) == H("09 97 02 4E 33")
    bad_write = with_crc(H("09 17 07 D0 00 02 07 D0 00 02 04 00 E6 3C C8"))  # write to the inputs
    assert line.ask(bad_write, 5) == H("09 97 02 4E 33")
    bad_count = with_crc(H("09 17 07 D0 00 02 03 E9 00 02 02 00 E6"))  # byte count 2 for 2 registers
    assert line.ask(bad_count, 5) == H("09 97 03 8F F3")
    assert em.output == bytearray(16)


@pytest.mark.parametrize("request_hex, answer_hex", [
    ("09 03 07 D0 00 00", "09 83 03 80 F3"),  # quantity 0
    ("09 04 07 D0 00 00", "09 84 03 82 C3"),
    ("09 04 07 D0 00 7E", "09 84 03 82 C3"),  # 126 > 125: a value error before the address error
    ("09 04 07 D7 00 02", "09 84 02 43 03"),  # 2007-2008: past the last input register
    ("09 04 03 E8 00 01", "09 84 02 43 03"),  # FC04 has no output registers
    ("09 10 03 E8 00 00 00", "09 90 03 8D C3"),  # FC16 quantity 0
    ("09 10 03 E8 00 02 02 00 01", "09 90 03 8D C3"),  # byte count 2 for 2 registers
    ("09 10 07 D0 00 01 02 00 01", "09 90 02 4C 03"),  # writing the inputs
    ("09 10 03 EF 00 02 04 00 01 00 00", "09 90 02 4C 03"),  # 1007-1008: past the last output register
])
def test_quantities_then_addresses_as_the_specification_orders_them(slave, request_hex, answer_hex):
    em, line = slave
    assert line.ask(with_crc(H(request_hex)), 5) == H(answer_hex)
    assert em.output == bytearray(16)


@pytest.mark.parametrize("request_hex, n", [("09 04 07 D0 00 08", 21), ("09 03 07 D0 00 08", 21),
                                            ("09 03 03 E8 00 08", 21), ("09 04 07 D7 00 01", 7)])
def test_every_register_the_devices_have_is_served(slave, request_hex, n):
    em, line = slave
    answer = line.ask(with_crc(H(request_hex)), n)
    assert len(answer) == n and answer[1] == H(request_hex)[1] and answer[2] == n - 5
