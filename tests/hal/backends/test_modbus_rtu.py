"""Modbus RTU framing: CRC-16/MODBUS and the frames of the Robotiq 2F-85/2F-140 manual.

Frames from the 2F-85 & 2F-140 instruction manual, section 4.8 "Modbus RTU example"
(activation, close, open at full speed and force, status reads; see
docs/protocols/robotiq-2f.md for the page references).
"""
from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.backends import modbus_rtu as mb
from hal.errors import ProtocolError
from sim.devices import modbus_server
from scripted_port import ScriptedPort

H = bytes.fromhex

MANUAL_FRAMES = [
    "09 10 03 E8 00 03 06 00 00 00 00 00 00 73 30",  # activation request: clear rACT
    "09 10 03 E8 00 03 06 01 00 00 00 00 00 72 E1",  # activation request: set rACT
    "09 10 03 E8 00 03 01 30",  # FC16 response
    "09 04 07 D0 00 01 30 0F",  # read gripper status (FC04, 1 register)
    "09 04 02 11 00 54 A1",  # activation in progress
    "09 04 02 31 00 4D 61",  # activation completed
    "09 10 03 E8 00 03 06 09 00 00 FF FF FF 42 29",  # close, full speed and force
    "09 04 07 D0 00 03 B1 CE",  # read 3 status registers
    "09 04 06 39 00 00 00 BB 10 71 06",  # opening, in motion
    "09 04 06 B9 00 00 FF BD 00 5C 9A",  # grasp completed, object detected
    "09 10 03 E8 00 03 06 09 00 00 00 FF FF 72 19",  # open, full speed and force
    "09 04 06 F9 00 00 00 0D 00 17 AA",  # opening completed
    "09 03 07 D0 00 01 85 CF",  # read status with FC03
    "09 03 07 D0 00 03 04 0E",  # read 3 status registers with FC03
]


def test_crc_check_value_of_the_catalogue():
    assert mb.crc16(b"123456789") == 0x4B37  # CRC-16/MODBUS check value (reveng catalogue)
    assert modbus_server.crc16(b"123456789") == 0x4B37


@pytest.mark.parametrize("frame", MANUAL_FRAMES)
def test_every_manual_frame_carries_a_valid_crc_low_byte_first(frame):
    b = H(frame)
    assert mb.crc_ok(b)
    assert mb.with_crc(b[:-2]) == b
    assert modbus_server.with_crc(b[:-2]) == b


def test_request_builders_give_the_manual_bytes():
    assert mb.write_registers_request(9, 1000, [0, 0, 0]) == H(MANUAL_FRAMES[0])
    assert mb.write_registers_request(9, 1000, [0x0100, 0, 0]) == H(MANUAL_FRAMES[1])
    assert mb.read_registers_request(9, mb.READ_INPUT, 2000, 1) == H("09 04 07 D0 00 01 30 0F")
    assert mb.read_registers_request(9, mb.READ_INPUT, 2000, 3) == H("09 04 07 D0 00 03 B1 CE")
    assert mb.read_registers_request(9, mb.READ_HOLDING, 2000, 1) == H("09 03 07 D0 00 01 85 CF")
    assert mb.read_registers_request(9, mb.READ_HOLDING, 2000, 3) == H("09 03 07 D0 00 03 04 0E")
    assert mb.write_registers_request(9, 1000, [0x0900, 0x00FF, 0xFFFF]) == H(MANUAL_FRAMES[6])


def test_manual_responses_parse():
    read1 = H("09 04 07 D0 00 01 30 0F")
    assert mb.parse_response("g", "op", read1, H("09 04 02 31 00 4D 61")) == [0x3100]
    read3 = H("09 04 07 D0 00 03 B1 CE")
    assert mb.parse_response("g", "op", read3, H("09 04 06 B9 00 00 FF BD 00 5C 9A")) == [0xB900, 0x00FF, 0xBD00]
    write = H(MANUAL_FRAMES[0])
    assert mb.parse_response("g", "op", write, H("09 10 03 E8 00 03 01 30")) == H("09 10 03 E8 00 03")


@pytest.mark.parametrize("frame, match", [
    ("09 04 02 31 00 4D 62", "bad CRC"),
    ("0A 04 02 31 00", "slave 10"),
    ("09 03 02 31 00", "function 0x03"),
    ("09 84 02", "exception 0x02 \\(illegal data address\\)"),
    ("09 04 04 31 00 00 00", "byte count"),
    ("09 04", "short frame"),
])
def test_bad_responses_are_protocol_errors_naming_device_and_operation(frame, match):
    body = H(frame)
    if len(body) >= 3 and frame != "09 04 02 31 00 4D 62":
        body = mb.with_crc(body)
    with pytest.raises(ProtocolError, match=f"gripper: reading: .*{match}"):
        mb.parse_response("gripper", "reading", H("09 04 07 D0 00 01 30 0F"), body)


def test_write_echo_must_match():
    request = H(MANUAL_FRAMES[0])
    with pytest.raises(ProtocolError, match="echo"):
        mb.parse_response("g", "op", request, mb.with_crc(H("09 10 03 E9 00 03")))


def test_registers_round_trip_big_endian():
    assert mb.bytes_to_registers(H("B9 00 00 FF BD 00")) == [0xB900, 0x00FF, 0xBD00]
    assert mb.registers_to_bytes([0xB900, 0x00FF]) == H("B9 00 00 FF")


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=64), st.sampled_from([H("09 04 07 D0 00 03 B1 CE"), H(MANUAL_FRAMES[1]),
                                                 H("09 03 07 D0 00 01 85 CF")]))
def test_arbitrary_bytes_only_ever_raise_protocol_error(data, request):
    try:
        mb.parse_response("gripper", "fuzz", request, data)
    except ProtocolError:
        pass


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=2, max_size=40))
def test_arbitrary_bytes_with_a_valid_crc_only_ever_raise_protocol_error(body):
    try:
        mb.parse_response("gripper", "fuzz", H("09 04 07 D0 00 03 B1 CE"), mb.with_crc(body))
    except ProtocolError:
        pass


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=64))
def test_the_link_reading_arbitrary_bytes_raises_only_protocol_error_or_timeout(reply):
    from hal.errors import DeviceTimeout

    link = mb.ModbusRtuLink("gripper", "scripted://", 9, timeout=0.01, opener=lambda *a: ScriptedPort(reply))
    try:
        link.read_registers("reading", 2000, 3)
    except (ProtocolError, DeviceTimeout):
        pass


def test_the_link_over_a_scripted_port_reads_the_manual_answer():
    port = ScriptedPort(H("09 04 06 B9 00 00 FF BD 00 5C 9A"))
    link = mb.ModbusRtuLink("gripper", "scripted://", 9, opener=lambda *a: port)
    assert link.read_registers("reading", 2000, 3) == [0xB900, 0x00FF, 0xBD00]
    assert port.written == H("09 04 07 D0 00 03 B1 CE")
