"""ABB arm over the open_abb RAPID socket protocol (`backend = "abb"`).

The controller runs open_abb's `SERVER.mod` (motion, port 5000) and `LOGGER.mod` (pose
stream, port 5001), as labs already do, plus pickfirst's `rapid/PICKFIRST_SEARCH.mod`
for the guarded move (code 40, RAPID `SearchL` on a digital input). The wire format is
in `hal/backends/abb_protocol.py` and docs/protocols/abb-rapid.md.

Behaviour a cell relies on:

- HAL poses (metres, quaternion x, y, z, w, in the cell's frame) become RAPID targets
  (mm, q1..q4 scalar first) in the work object set at configure time (`work_object`:
  the cell frame as seen from the robot base), for the tool set at configure time.
- Every read has a timeout. Replies to settings and queries must come within
  `reply_timeout`; a motion's reply within `motion_timeout_scale` x its expected
  duration (distance / speed, rotation / orientation speed) + `motion_timeout_margin`.
- A socket the controller drops while a motion runs (SERVER.mod's error handler closes
  it on a motion fault: collision, joint limit, emergency stop) is a DeviceDisconnected
  naming the command: the arm goes to FAULT and `recover()` reconnects (the server
  listens again at once). A timeout closes the socket too (a late reply would be read
  as the answer to the next command). After a protocol error the driver reconnects
  on the next command: nothing moved that it does not know of.
- Motions are actions (`start_move_to`, `start_guarded_move`, `start_move_joints`): the
  RAPID exchange runs in a worker thread and the tree polls it; `action.progress()` is
  the latest pose of the LOGGER.mod stream. SERVER.mod reads nothing while a motion
  runs, so stopping one needs a second channel: with `stop_port` set (pickfirst's
  `rapid/PICKFIRST_STOP.mod`, a background task), `stop()` sends `stop #` there and the
  robot stops on its path (MoveL then answers as done, SearchL with no hit). Without
  it, `stop()` waits for the motion to end.
"""
from __future__ import annotations

import logging
import math
import select
import socket
import threading
import time
from typing import Any, ClassVar

import numpy as np

from hal.actions import Action, ThreadAction
from hal.backends import abb_protocol as proto
from hal.backends.emulation import EMULATION_SECTION
from hal.errors import (DeviceDisconnected, DeviceTimeout, HalError, MotionTimeout, ProtectiveStop, ProtocolError,
                        SafetyViolation)
from hal.interfaces import Arm, Health
from hal.registry import BackendContext, Option
from hal.kinematics import SerialArm, arm_model, matrix_pose, pose_matrix
from hal.safety import SafetyEnvelope
from hal.types import GuardedMoveResult, Pose, ToolSpec

log = logging.getLogger(__name__)

IDENTITY_FRAME = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
MOTIONS = ("MoveL", "MoveAbsJ", "SearchL")  # the commands whose loss may be a protective stop


def _frame(value: list | None, what: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    v = list(IDENTITY_FRAME if value is None else value)
    if len(v) != 7 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
        raise ValueError(f"{what}: expected [x, y, z, qx, qy, qz, qw] (metres, unit quaternion), got {value!r}")
    q = v[3:]
    n = math.sqrt(sum(x * x for x in q))
    if n < 1e-9:
        raise ValueError(f"{what}: {q} is not a quaternion")
    return tuple(v[:3]), tuple(x / n for x in q)


def _base_in_cell(work_object: list | None) -> Pose:
    """Where the robot's base stands in the cell frame: the inverse of the work object
    (the cell frame as the base sees it)."""
    pos, q = _frame(work_object, "work_object")
    return matrix_pose(np.linalg.inv(pose_matrix(Pose.from_arrays(pos, q))))


class AbbRapidArm(Arm):
    """An ABB robot running open_abb SERVER.mod (+ PICKFIRST_SEARCH.mod), over TCP."""

    OPTIONS: ClassVar[dict[str, Option]] = {
        "host": Option(str, doc="controller address, e.g. 192.168.125.1"),
        "port": Option(int, 5000, "SERVER.mod motion port"),
        "logger_port": Option(int, 5001, "LOGGER.mod pose stream port (0: do not connect)"),
        "stop_port": Option(int, 0, "PICKFIRST_STOP.mod port for stopping a motion (0: none; stop waits)"),
        "home": Option(list, doc="home TCP position [x, y, z], metres, cell frame"),
        "home_orientation": Option(list, [1.0, 0.0, 0.0, 0.0], "home TCP orientation [qx, qy, qz, qw]"),
        "speed": Option((int, float), None, "default TCP speed, m/s (default: the safety limit)"),
        "orientation_speed": Option((int, float), 180.0, "TCP reorientation speed, deg/s (speeddata v_ori)"),
        "zone": Option(str, "fine", "zonedata of moves: 'fine' (stop point) or z0, z1, z5, ..., z200"),
        "tool": Option(list, None, "TCP in the flange frame [x, y, z, qx, qy, qz, qw], metres (default: tool0)"),
        "work_object": Option(list, None, "cell frame in the robot base frame [x, y, z, qx, qy, qz, qw], metres"),
        "connect_timeout": Option((int, float), 5.0, "seconds to connect (retried while the server restarts)"),
        "reply_timeout": Option((int, float), 2.0, "seconds for the reply to a setting or a query"),
        "motion_timeout_scale": Option((int, float), 1.5, "motion timeout = scale x expected duration + margin"),
        "motion_timeout_margin": Option((int, float), 5.0, "seconds added to every motion timeout"),
        "reply_grace": Option((int, float), 0.002, "seconds to wait for the rest of a reply's last field"),
        "model": Option(str, None, "arm model for checking joint motions (hal/kinematics.py: irb1600-1.45)"),
        "dh": Option(list, None, "or the arm's DH table: [[a m, alpha deg, d m, theta offset deg], ...]"),
        "joint_limits_deg": Option(list, None, "with dh: [[low, high], ...] per joint, degrees"),
        "acceleration": Option((int, float), None, "TCP acceleration the controller's AccSet allows, m/s^2 "
                                                   "(required when safety.max_acceleration is set)"),
    }
    SECTIONS: ClassVar[dict[str, dict[str, Option]]] = {"emulation": EMULATION_SECTION}

    def __init__(self, name: str, safety: SafetyEnvelope | None, host: str, port: int = 5000,
                 logger_port: int = 5001, home: list | tuple = (0.6, 0.0, 0.55),
                 home_orientation: list | tuple = (1.0, 0.0, 0.0, 0.0), speed: float | None = None,
                 orientation_speed: float = 180.0, zone: str = "fine", tool: list | None = None,
                 work_object: list | None = None, connect_timeout: float = 5.0, reply_timeout: float = 2.0,
                 motion_timeout_scale: float = 1.5, motion_timeout_margin: float = 5.0,
                 reply_grace: float = 0.002, stop_port: int = 0, model: str | None = None,
                 dh: list | None = None, joint_limits_deg: list | None = None,
                 acceleration: float | None = None) -> None:
        super().__init__(name, safety, speed)
        self.kinematics = None if model is None and dh is None else SerialArm(
            arm_model(model, dh, joint_limits_deg), _base_in_cell(work_object))
        self.acceleration = None if acceleration is None else float(acceleration)
        self.host, self.port, self.logger_port = str(host), int(port), int(logger_port)
        self.stop_port = int(stop_port)
        self.home_pose_value = Pose.from_arrays(home, home_orientation)
        self.orientation_speed = float(orientation_speed)
        proto.encode_set_zone(zone)  # validates the name
        self.zone = zone
        self.tool_frame = _frame(tool, "tool")
        self._tool_option = tool is not None
        self.work_object = _frame(work_object, "work_object")
        self.connect_timeout = float(connect_timeout)
        self.reply_timeout = float(reply_timeout)
        self.motion_timeout_scale = float(motion_timeout_scale)
        self.motion_timeout_margin = float(motion_timeout_margin)
        self.reply_grace = float(reply_grace)
        self._sock: socket.socket | None = None
        self._lock = threading.RLock()
        self._sent_speed: float | None = None
        self._logger: _LoggerClient | None = None
        self.last_latency_s: float | None = None

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> "AbbRapidArm":
        return cls(name, context.safety, **options)

    @property
    def endpoint(self) -> str:
        return f"{self.host}:{self.port}"

    # -- lifecycle -----------------------------------------------------------------------
    def _on_configure(self) -> None:
        limit = self.safety.max_acceleration
        if limit is not None:  # SERVER.mod cannot set AccSet: the controller's setting is declared, and checked
            if self.acceleration is None:
                raise SafetyViolation(self.name, "configure", f"safety.max_acceleration is {limit} m/s^2 but the "
                                      "arm's `acceleration` (what the controller's AccSet allows) is not declared")
            self.safety.check_acceleration(self.name, "configure", self.acceleration)
        self._connect("configure")
        if self.logger_port:
            self._logger = _LoggerClient(self.name, self.host, self.logger_port, self.connect_timeout)
            self._logger.start()

    def _on_activate(self) -> None:
        self._transact("activate", proto.encode_ping(), proto.PING, self.reply_timeout)

    def _on_close(self) -> None:
        with self._lock:
            if self._sock is not None:
                try:
                    self._sock.sendall(proto.encode_close())  # SERVER.mod: close, listen again; no reply
                except OSError:
                    pass
            self._drop()
        if self._logger is not None:
            self._logger.stop()
            self._logger = None

    # -- transport -----------------------------------------------------------------------
    def _connect(self, operation: str) -> None:
        """Connect (retrying while SERVER.mod re-listens after a drop), then ping and send
        the tool, work object, zone and speed. Once, bytes that answer none of these requests
        make it start afresh on a new connection: SERVER.mod's error handler RETRYs the
        instruction a dropped client left (a MoveL stopped by a motion error, a reply it could
        not send) when the next client connects, and sends that reply as its first bytes."""
        with self._lock:
            deadline = time.monotonic() + self.connect_timeout
            try:
                self._connect_once(operation, deadline)
            except ProtocolError as exc:
                log.warning("%s: %s: %s; connecting again (a reply SERVER.mod owed a previous "
                            "connection?)", self.name, operation, exc)
                self._connect_once(operation, deadline)

    def _connect_once(self, operation: str, deadline: float) -> None:
        with self._lock:
            self._drop()
            last: OSError | None = None
            while True:
                try:
                    sock = socket.create_connection((self.host, self.port),
                                                    timeout=max(0.05, deadline - time.monotonic()))
                    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    break
                except OSError as exc:
                    last = exc
                    if time.monotonic() + 0.1 >= deadline:
                        raise DeviceDisconnected(self.name, operation,
                                                 f"cannot connect to the RAPID server at {self.endpoint} "
                                                 f"within {self.connect_timeout:.1f} s ({last})") from exc
                    time.sleep(0.1)
            self._sock = sock
            self._sent_speed = None
            # the server may still be finishing with a previous client (SERVER.mod serves one at a time)
            first = max(self.reply_timeout, deadline - time.monotonic())
            self._transact(operation, proto.encode_ping(), proto.PING, first)
            self._send_tool(operation, self.tool)  # after a reconnect: the tool that was active
            pos, q = proto.to_rapid(self.work_object[0], self.work_object[1])
            self._transact(operation, proto.encode_set_wobj(pos, q), proto.SET_WOBJ, self.reply_timeout)
            self._transact(operation, proto.encode_set_zone(self.zone), proto.SET_ZONE, self.reply_timeout)
            self._ensure_speed(operation, self._speed)

    # -- tools ---------------------------------------------------------------------------
    def _frame_of(self, tool: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The TCP of `tool` in the flange frame: its [tools.NAME] declaration, else the `tool` option."""
        if tool in self._specs:
            tcp = self._specs[tool].tcp
            return tuple(tcp.position), tuple(tcp.orientation)
        return self.tool_frame

    def _send_tool(self, operation: str, tool: str) -> None:
        pos, q = proto.to_rapid(*self._frame_of(tool))
        self._transact(operation, proto.encode_set_tool(pos, q), proto.SET_TOOL, self.reply_timeout)

    def _accept_tool(self, spec: ToolSpec) -> None:
        if self._tool_option:
            raise ValueError(f"{self.name}: the arm's `tool` option and [tools.{spec.name}] both give a TCP; "
                             "with tools declared, give each its `tcp` there and drop the option")

    def _set_tool(self, name: str) -> None:
        """SERVER.mod's set tool (code 6): the TCP moves to the new tool's; nothing moves."""
        with self._lock:
            self._send_tool("set_tool", name)

    def _drop(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass
        self._sock = None

    def _transact(self, operation: str, message: bytes, code: int, timeout: float) -> proto.Reply:
        """Send one message, read its reply within `timeout` seconds (never longer)."""
        name = proto.COMMAND_NAMES.get(code, str(code))
        with self._lock:
            if self._sock is None:  # dropped after a protocol error: reconnecting is safe
                self._connect(operation)
            sock = self._sock
            assert sock is not None
            started = time.monotonic()
            try:
                sock.sendall(message)
            except OSError as exc:
                self._drop()
                raise DeviceDisconnected(self.name, operation, f"sending {name} to {self.endpoint}: {exc}") from exc
            fields = proto.REPLY_FIELDS.get(code, 0)
            buf = b""
            deadline = started + timeout
            while not proto.reply_complete(buf, fields):
                if len(buf) > proto.MAX_MESSAGE:
                    self._drop()
                    raise ProtocolError(self.name, operation, f"reply to {name} runs past {proto.MAX_MESSAGE} "
                                                              f"bytes without parsing: {buf[:80]!r}")
                chunk = self._recv(sock, deadline, operation, name, timeout, buf)
                buf += chunk
                try:
                    proto.check_partial(buf, code, self.name, operation)
                except ProtocolError:
                    self._drop()
                    raise
            if fields:  # the last field has no terminator: give its tail a moment to arrive
                while True:
                    ready, _, _ = select.select([sock], [], [], self.reply_grace)
                    if not ready:
                        break
                    try:
                        chunk = sock.recv(256)
                    except OSError:
                        break
                    if not chunk:
                        break
                    buf += chunk
            self.last_latency_s = time.monotonic() - started
            try:
                return proto.parse_reply(buf, code, self.name, operation)
            except ProtocolError:
                self._drop()  # the stream may be out of step: start afresh on the next command
                raise

    def _recv(self, sock: socket.socket, deadline: float, operation: str, name: str, timeout: float,
              buf: bytes) -> bytes:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            self._drop()
            said = f"no reply to {name} from {self.endpoint} within {timeout:.2f} s (got {buf[:80]!r})"
            if name in MOTIONS:  # an e-stop or motion supervision may have halted it: latch
                raise MotionTimeout(self.name, operation, f"{said}: the motion may have been stopped for safety "
                                                          "(emergency stop, motion supervision); see the controller")
            raise DeviceTimeout(self.name, operation, said)
        try:
            ready, _, _ = select.select([sock], [], [], remaining)
            if not ready:
                return b""  # the loop re-checks the deadline
            chunk = sock.recv(256)
        except OSError as exc:
            self._drop()
            raise DeviceDisconnected(self.name, operation, f"reading the reply to {name} from {self.endpoint}: "
                                                           f"{exc}") from exc
        if not chunk:
            self._drop()
            said = f"the controller at {self.endpoint} closed the connection during {name}"
            if name in MOTIONS:  # a motion error: a person must look first
                raise ProtectiveStop(self.name, operation, f"{said} while the motion ran: the controller "
                                     "drops the socket on a motion fault (collision, joint limit, emergency "
                                     "stop); see its event log, acknowledge, then recover()")
            raise DeviceDisconnected(self.name, operation, said)
        return chunk

    # -- commands ------------------------------------------------------------------------
    def _ensure_speed(self, operation: str, speed: float) -> None:
        if self._sent_speed is not None and abs(self._sent_speed - speed) < 1e-9:
            return
        msg = proto.encode_set_speed(speed * 1000.0, self.orientation_speed)
        self._transact(operation, msg, proto.SET_SPEED, self.reply_timeout)
        self._sent_speed = speed

    def _motion_timeout(self, start: Pose, target: Pose, speed: float) -> float:
        expected = start.distance_to(target) / speed + math.degrees(start.angle_to(target)) / self.orientation_speed
        return self.motion_timeout_scale * expected + self.motion_timeout_margin

    def _pose_from(self, data: tuple[float, ...], operation: str) -> Pose:
        pos, q = proto.from_rapid(data[0:3], data[3:7])
        try:
            return Pose.from_arrays(pos, q)
        except ValueError as exc:
            raise ProtocolError(self.name, operation, f"the controller reported {data}: {exc}") from exc

    def _query_pose(self, operation: str) -> Pose:
        reply = self._transact(operation, proto.encode_get_cartesian(), proto.GET_CARTESIAN, self.reply_timeout)
        return self._pose_from(reply.data, operation)

    def _pose(self) -> Pose:
        return self._query_pose("pose")

    def _joints(self) -> tuple[float, ...]:
        reply = self._transact("joints", proto.encode_get_joints(), proto.GET_JOINTS, self.reply_timeout)
        return tuple(math.radians(v) for v in reply.data)

    def _move_to(self, target: Pose, speed: float) -> Pose:
        with self._lock:
            start = self._query_pose("move_to")
            self._ensure_speed("move_to", speed)
            pos, q = proto.to_rapid(target.position, target.orientation)
            self._transact("move_to", proto.encode_move_l(pos, q), proto.MOVE_L,
                           self._motion_timeout(start, target, speed))
            return self._query_pose("move_to")

    def _guarded_move(self, target: Pose, speed: float) -> GuardedMoveResult:
        with self._lock:
            start = self._query_pose("guarded_move")
            self._ensure_speed("guarded_move", speed)
            pos, q = proto.to_rapid(target.position, target.orientation)
            reply = self._transact("guarded_move", proto.encode_search_l(pos, q), proto.SEARCH_L,
                                   self._motion_timeout(start, target, speed))
            result = proto.parse_search(reply, self.name, "guarded_move")
            stop = self._pose_from((*result.position_mm, *result.q_wxyz), "guarded_move")
            return GuardedMoveResult(result.hit, stop, start.distance_to(stop))

    def start_move_joints(self, joints_rad: tuple[float, ...] | list[float], speed: float | None = None) -> Action[None]:
        """Start a MoveAbsJ to six joint angles (radians). The whole joint path is checked
        first: joint limits, and the TCP's curve (forward kinematics of `model` or `dh`)
        against the envelope with the active tool and what it holds; without kinematics
        a joint motion cannot be checked, and is refused."""
        v = self._speed if speed is None else float(speed)
        self.safety.check_speed(self.name, "move_joints", v)
        if self.kinematics is None:
            raise SafetyViolation(self.name, "move_joints", "the arm has no kinematics (devices.<arm>.model or dh): "
                                                            "a joint motion's path cannot be checked")
        arm = self.kinematics.with_tcp(Pose.from_arrays(*self._frame_of(self.tool)))
        self.safety.check_joint_move(self.name, "move_joints", self.joints(), joints_rad, arm, self.body())
        self._known = None
        joints = [math.degrees(j) for j in joints_rad]

        def run() -> None:
            with self._lock:
                self._ensure_speed("move_joints", v)
                self._transact("move_joints", proto.encode_move_abs_j(joints), proto.MOVE_ABS_J,
                               self.motion_timeout_scale * 30.0 + self.motion_timeout_margin)
        return self._begin("move_joints", self._motion, "move_joints", run)

    def move_joints(self, joints_rad: tuple[float, ...] | list[float], speed: float | None = None) -> None:
        """MoveAbsJ to six joint angles (radians), blocking: `start_move_joints(...).wait()`."""
        self.start_move_joints(joints_rad, speed).wait()

    # -- actions -------------------------------------------------------------------------
    def _start_move_to(self, target: Pose, speed: float) -> Action[Pose]:
        return self._motion("move_to", lambda: self._move_to(target, speed))

    def _start_guarded_move(self, target: Pose, speed: float) -> Action[GuardedMoveResult]:
        return self._motion("guarded_move", lambda: self._guarded_move(target, speed))

    def _motion(self, operation: str, run) -> Action[Any]:
        """A motion's RAPID exchange in a worker thread; stopped through the stop channel."""
        return ThreadAction(self, operation, run, stop_fn=self._send_stop if self.stop_port else None,
                            progress=self.logged_pose)

    def _send_stop(self) -> None:
        """`stop #` on the stop channel; returns once the controller says the robot stands still."""
        try:
            with socket.create_connection((self.host, self.stop_port), timeout=self.connect_timeout) as sock:
                sock.settimeout(self.reply_timeout)
                sock.sendall(b"stop #")
                reply = b""
                while not reply.endswith(b"1") and not reply.endswith(b"0"):
                    chunk = sock.recv(16)
                    if not chunk:
                        break
                    reply += chunk
        except OSError as exc:
            raise DeviceDisconnected(self.name, "stop", f"stop channel {self.host}:{self.stop_port}: {exc}") from exc
        if reply.strip() != b"stop 1":
            raise ProtocolError(self.name, "stop", f"the stop channel answered {reply!r}, not b'stop 1'")

    def _home_pose(self) -> Pose:
        return self.home_pose_value

    # -- monitoring ----------------------------------------------------------------------
    def logged_pose(self) -> tuple[Pose, float] | None:
        """The latest pose from the LOGGER.mod stream and its age in seconds (None if none yet)."""
        if self._logger is None:
            return None
        return self._logger.latest()

    def health(self) -> Health:
        h = super().health()
        if self._logger is not None and self._logger.error is not None and h.ok:
            return Health(h.state, h.ok, f"logger: {self._logger.error}")
        return h


class _LoggerClient:
    """Reads LOGGER.mod's stream in a thread; keeps the latest cartesian record."""

    def __init__(self, device: str, host: str, port: int, connect_timeout: float) -> None:
        self.device, self.host, self.port = device, host, port
        self.connect_timeout = connect_timeout
        self._stop = threading.Event()
        self._latest: tuple[Pose, float] | None = None
        self.error: HalError | None = None
        self.records = 0
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        try:
            self._sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout)
        except OSError as exc:
            raise DeviceDisconnected(self.device, "configure", f"cannot connect to the RAPID logger at "
                                                               f"{self.host}:{self.port} ({exc})") from exc
        self._sock.settimeout(0.2)
        self._thread = threading.Thread(target=self._run, name=f"{self.device}-logger", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        buf = b""
        sock = self._sock
        assert sock is not None
        while not self._stop.is_set():
            try:
                chunk = sock.recv(4096)
            except socket.timeout:
                continue
            except OSError as exc:
                self.error = DeviceDisconnected(self.device, "logger", str(exc))
                return
            if not chunk:
                self.error = DeviceDisconnected(self.device, "logger", "the controller closed the logger stream")
                return
            records, buf = proto.split_logger_stream(buf + chunk)
            if len(buf) > 4 * proto.MAX_MESSAGE:
                buf = b""
            for raw in records:
                try:
                    rec = proto.parse_logger_record(raw, self.device, "logger")
                except ProtocolError as exc:
                    self.error = exc
                    continue
                self.records += 1
                if rec.kind == 0:
                    pos, q = proto.from_rapid(rec.values[0:3], rec.values[3:7])
                    try:
                        self._latest = (Pose.from_arrays(pos, q), time.monotonic())
                    except ValueError:
                        continue

    def latest(self) -> tuple[Pose, float] | None:
        got = self._latest
        return None if got is None else (got[0], time.monotonic() - got[1])

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)  # it wakes every 0.2 s to look at the flag
        if self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass
