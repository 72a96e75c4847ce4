"""The open_abb RAPID socket protocol, as bytes: encoders and parsers, no I/O.

Reference: robotics/open_abb, `RAPID/SERVER.mod` (the server running on the controller),
`RAPID/LOGGER.mod` (the pose stream) and `abb_node/packages/abb_communications/abb.py`
(the reference Python client, whose number formats are copied here exactly). The full
description, with frames quoted from those files, is in docs/protocols/abb-rapid.md.

    request   "<code> <p1> <p2> ... #"      ASCII, at most 80 characters (a RAPID string)
    reply     "<code> <ok> <data...>"       ok: 1 SERVER_OK, 0 SERVER_BAD_MSG; no terminator
    logger    "# 0 <date> <time> <clock> x y z q1 q2 q3 q4"   cartesian, mm
              "# 1 <date> <time> <clock> j1 j2 j3 j4 j5 j6"    joints, degrees

Positions are millimetres, quaternions scalar first (RAPID's q1..q4 = w, x, y, z),
joint angles degrees. Every parser here raises only `hal.errors.ProtocolError`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from hal.errors import ProtocolError

MAX_MESSAGE = 80  # RAPID strings hold at most 80 characters

PING, MOVE_L, MOVE_ABS_J, GET_CARTESIAN, GET_JOINTS = 0, 1, 2, 3, 4
SET_TOOL, SET_WOBJ, SET_SPEED, SET_ZONE = 6, 7, 8, 9
SEARCH_L = 40  # pickfirst extension: guarded move (rapid/PICKFIRST_SEARCH.mod)
CLOSE = 99

# data fields of a successful reply, per code
REPLY_FIELDS = {PING: 0, MOVE_L: 0, MOVE_ABS_J: 0, GET_CARTESIAN: 7, GET_JOINTS: 6, SET_TOOL: 0, SET_WOBJ: 0,
                SET_SPEED: 0, SET_ZONE: 0, SEARCH_L: 8}

COMMAND_NAMES = {PING: "ping", MOVE_L: "MoveL", MOVE_ABS_J: "MoveAbsJ", GET_CARTESIAN: "get cartesian",
                 GET_JOINTS: "get joints", SET_TOOL: "set tool", SET_WOBJ: "set work object",
                 SET_SPEED: "set speed", SET_ZONE: "set zone", SEARCH_L: "SearchL", CLOSE: "close"}

# open_abb abb.py zone_dict: [pzone_tcp mm, pzone_ori mm, zone_ori deg]
ZONES = {"z0": (0.3, 0.3, 0.03), "z1": (1, 1, 0.1), "z5": (5, 8, 0.8), "z10": (10, 15, 1.5),
         "z15": (15, 23, 2.3), "z20": (20, 30, 3), "z30": (30, 45, 4.5), "z50": (50, 75, 7.5),
         "z100": (100, 150, 15), "z200": (200, 300, 30)}


# -- units -----------------------------------------------------------------------------
def to_rapid(position_m, orientation_xyzw) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """HAL pose (metres, quaternion x, y, z, w) -> RAPID (mm, q1..q4 = w, x, y, z)."""
    x, y, z = (1000.0 * float(v) for v in position_m)
    qx, qy, qz, qw = (float(v) for v in orientation_xyzw)
    return (x, y, z), (qw, qx, qy, qz)


def from_rapid(position_mm, q_wxyz) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """RAPID (mm, q1..q4) -> HAL (metres, quaternion x, y, z, w)."""
    x, y, z = (float(v) / 1000.0 for v in position_mm)
    qw, qx, qy, qz = (float(v) for v in q_wxyz)
    return (x, y, z), (qx, qy, qz, qw)


# -- requests ----------------------------------------------------------------------------
def _message(code: int, fields: list[str]) -> bytes:
    text = f"{code:02d} " + "".join(f + " " for f in fields) + "#"
    if len(text) > MAX_MESSAGE:
        raise ValueError(f"message {text!r} is {len(text)} characters; RAPID strings hold {MAX_MESSAGE}")
    return text.encode("ascii")


def format_pose(position_mm, q_wxyz) -> list[str]:
    """abb.py format_pose: positions "+08.1f", quaternion "+08.5f"."""
    return [format(float(v), "+08.1f") for v in position_mm] + [format(float(v), "+08.5f") for v in q_wxyz]


def encode_ping() -> bytes:
    return _message(PING, [])


def encode_move_l(position_mm, q_wxyz) -> bytes:
    return _message(MOVE_L, format_pose(position_mm, q_wxyz))


def encode_move_abs_j(joints_deg) -> bytes:
    joints = list(joints_deg)
    if len(joints) != 6:
        raise ValueError(f"MoveAbsJ takes 6 joint angles, got {len(joints)}")
    return _message(MOVE_ABS_J, [format(float(j), "+08.2f") for j in joints])


def encode_get_cartesian() -> bytes:
    return _message(GET_CARTESIAN, [])


def encode_get_joints() -> bytes:
    return _message(GET_JOINTS, [])


def encode_set_tool(position_mm, q_wxyz) -> bytes:
    return _message(SET_TOOL, format_pose(position_mm, q_wxyz))


def encode_set_wobj(position_mm, q_wxyz) -> bytes:
    return _message(SET_WOBJ, format_pose(position_mm, q_wxyz))


def encode_set_speed(v_tcp_mm_s: float, v_ori_deg_s: float, v_leax: float = 50.0, v_reax: float = 50.0) -> bytes:
    """abb.py set_speed: "+08.1f", "+08.2f", "+08.1f", "+08.2f"."""
    return _message(SET_SPEED, [format(float(v_tcp_mm_s), "+08.1f"), format(float(v_ori_deg_s), "+08.2f"),
                                format(float(v_leax), "+08.1f"), format(float(v_reax), "+08.2f")])


def encode_set_zone(zone: str = "fine") -> bytes:
    """abb.py set_zone: "<finep 0|1> pzone_tcp pzone_ori zone_ori" as "+08.4f"; "fine" is a stop point."""
    if zone == "fine":
        finep, values = 1, (0.0, 0.0, 0.0)
    elif zone in ZONES:
        finep, values = 0, ZONES[zone]
    else:
        raise ValueError(f"unknown zone {zone!r}; expected 'fine' or one of {', '.join(ZONES)}")
    return _message(SET_ZONE, [str(finep)] + [format(float(v), "+08.4f") for v in values])


def encode_search_l(position_mm, q_wxyz) -> bytes:
    return _message(SEARCH_L, format_pose(position_mm, q_wxyz))


def encode_close() -> bytes:
    return _message(CLOSE, [])


# -- replies -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Reply:
    code: int
    ok: bool
    data: tuple[float, ...]


def _tokens(raw: bytes, device: str, operation: str) -> list[str]:
    try:
        text = bytes(raw).decode("ascii")
    except UnicodeDecodeError:
        raise ProtocolError(device, operation, f"reply {bytes(raw)[:80]!r} is not ASCII") from None
    if any(not (c.isprintable() or c in " \r\n\t") for c in text):
        raise ProtocolError(device, operation, f"reply {bytes(raw)[:80]!r} holds control characters")
    return text.split()


def _number(token: str, device: str, operation: str, raw: bytes) -> float:
    try:
        value = float(token)
    except ValueError:
        raise ProtocolError(device, operation, f"field {token[:20]!r} of reply {bytes(raw)[:80]!r} "
                                               f"is not a number") from None
    if not math.isfinite(value):
        raise ProtocolError(device, operation, f"field {token[:20]!r} of reply {bytes(raw)[:80]!r} is not finite")
    return value


def reply_complete(buffer: bytes, fields: int) -> bool:
    """Whether `buffer` holds a whole reply with `fields` data fields (replies have no
    terminator: "<code> <ok> " ends with a space; data replies end after the last field)."""
    tokens = bytes(buffer).split()
    if len(tokens) < 2:
        return False
    if tokens[1] != b"1" or fields == 0:
        return buffer[-1:] in (b" ", b"\n", b"\r") or len(tokens) > 2
    return len(tokens) >= 2 + fields


def check_partial(buffer: bytes, expected_code: int, device: str = "arm", operation: str = "reply") -> None:
    """Fail fast on bytes that can never become the reply to `expected_code` (not ASCII,
    control characters, a first field that is not the code), rather than wait them out."""
    _tokens(buffer, device, operation)
    tokens = bytes(buffer).split()
    first_done = len(tokens) >= 2 or (len(tokens) == 1 and buffer[-1:] in (b" ", b"\r", b"\n", b"\t"))
    if first_done and tokens[0] != str(expected_code).encode():
        raise ProtocolError(device, operation, f"reply {bytes(buffer)[:80]!r} does not start with the code "
                                               f"{expected_code}")


def parse_reply(raw: bytes, expected_code: int, device: str = "arm", operation: str = "reply") -> Reply:
    """Parse one reply to a command of `expected_code`. Raises ProtocolError only; a
    reply with ok = 0 (SERVER_BAD_MSG: the controller refused the message) too."""
    tokens = _tokens(raw, device, operation)
    if len(tokens) < 2:
        raise ProtocolError(device, operation, f"reply {bytes(raw)[:80]!r} is not '<code> <ok> ...'")
    if len(raw) > MAX_MESSAGE:
        raise ProtocolError(device, operation, f"reply of {len(raw)} bytes is longer than {MAX_MESSAGE}")
    code_f = _number(tokens[0], device, operation, raw)
    ok_f = _number(tokens[1], device, operation, raw)
    if code_f != int(code_f) or int(code_f) != expected_code:
        raise ProtocolError(device, operation, f"reply {bytes(raw)[:80]!r} answers code {tokens[0]}, "
                                               f"expected {expected_code}")
    if ok_f not in (0.0, 1.0):
        raise ProtocolError(device, operation, f"reply {bytes(raw)[:80]!r}: ok field {tokens[1]!r} is not 0 or 1")
    if ok_f == 0.0:
        name = COMMAND_NAMES.get(expected_code, str(expected_code))
        raise ProtocolError(device, operation, f"the controller refused the {name} message (SERVER_BAD_MSG)")
    data = tuple(_number(t, device, operation, raw) for t in tokens[2:])
    fields = REPLY_FIELDS.get(expected_code, len(data))
    if len(data) != fields:
        raise ProtocolError(device, operation, f"reply {bytes(raw)[:80]!r} has {len(data)} data fields, "
                                               f"expected {fields}")
    return Reply(int(code_f), True, data)


@dataclass(frozen=True)
class SearchResult:
    hit: bool
    position_mm: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float]


def parse_search(reply: Reply, device: str = "arm", operation: str = "guarded_move") -> SearchResult:
    flag, *rest = reply.data
    if flag not in (0.0, 1.0):
        raise ProtocolError(device, operation, f"SearchL hit flag {flag} is not 0 or 1")
    return SearchResult(flag == 1.0, tuple(rest[:3]), tuple(rest[3:7]))  # type: ignore[arg-type]


# -- the logger stream (port 5001) -------------------------------------------------------
@dataclass(frozen=True)
class LoggerRecord:
    kind: int  # 0 cartesian (mm, q1..q4), 1 joints (degrees)
    date: str
    time: str
    clock: float  # seconds on the controller's logger clock
    values: tuple[float, ...]


def split_logger_stream(buffer: bytes) -> tuple[list[bytes], bytes]:
    """Records are "# ..." strings sent back to back: a record is whole once the next '#' arrives.
    Returns the whole records and what is left to wait for."""
    parts = bytes(buffer).split(b"#")
    if len(parts) == 1:
        return [], parts[0]
    head, whole, rest = parts[0], parts[1:-1], parts[-1]
    records = [b"#" + p for p in whole]
    if head.strip():
        records.insert(0, head)  # bytes before the first '#': garbage, let the parser say so
    return records, b"#" + rest


def parse_logger_record(raw: bytes, device: str = "arm", operation: str = "logger") -> LoggerRecord:
    tokens = _tokens(raw, device, operation)
    if len(tokens) < 5 or tokens[0] != "#" or tokens[1] not in ("0", "1"):
        raise ProtocolError(device, operation, f"logger record {bytes(raw)[:80]!r} is not '# <0|1> date time ...'")
    kind = int(tokens[1])
    values = tuple(_number(t, device, operation, raw) for t in tokens[5:])
    expected = 7 if kind == 0 else 6
    if len(values) != expected:
        raise ProtocolError(device, operation, f"logger record {bytes(raw)[:80]!r} has {len(values)} values, "
                                               f"expected {expected}")
    return LoggerRecord(kind, tokens[2], tokens[3], _number(tokens[4], device, operation, raw), values)
