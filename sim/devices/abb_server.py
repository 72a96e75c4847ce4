"""An emulated ABB controller running open_abb's SERVER.mod and LOGGER.mod, on the pybullet cell.

It speaks the same bytes over TCP as the real server (see docs/protocols/abb-rapid.md):
requests "<code> <params> #", replies "<code> <ok> <data>", the logger's "# 0 ..." /
"# 1 ..." records on a second port, and pickfirst's extension code 40 (SearchL: a
guarded move that stops when the contact input rises, as rapid/PICKFIRST_SEARCH.mod).
Motions drive the world's floating effector at the commanded TCP speed, so simulated
time advances as the real move would take.

As strict as SERVER.mod (robotics/open_abb 15f4e34fbd5aa7160620a56a132b7259f5e48960):
each SocketReceive is one read of at most 80 bytes, split by ParseMsg exactly as the RAPID
code does (`sim.devices.abb_server_mod`: a field before '#' needs its space, two spaces
make an empty field, a field that is no number keeps its slot's old value, a second
message in the same read is lost, no '#' is answered with the previous code); every code
of SERVER.mod is served (0-9, the buffer 30-33, external axes 34 and 5, the circle 35-36,
robot info 98, close 99) plus 40; and main's ERROR (LONG_JMP_ALL_ERR) handler is modelled:
on a RAPID error it closes the sockets, waits for the next client and RETRYs the failed
instruction there, whose reply (reconnected := FALSE since open_abb PR #15) is then the
new connection's first bytes. So a MoveL stopped by a motion error goes on to its target
once the driver reconnects, and a reply the client reset the connection on goes to the next
client. `search_raises=True` models PICKFIRST_SEARCH.mod before issue #15, whose motion
errors reached that handler (a retried SearchL to the old target); the module now closes
the socket itself and returns, and nothing is retried.

Threads and the world: the server runs in its own thread and moves `world.effector`,
which (like all of pybullet) is not thread-safe. Every access it makes to the world
happens under `lock`; other emulators started on the same world must take the same
lock (`hal.backends.emulation` passes `sim.devices.sim_models.world_lock(world)`, the
one the serial/CAN emulators' models take). The sim backends of
the same deployment run in the caller's thread and take no lock: they are safe only
because the caller waits for the reply while a motion runs (it always does, unless a
reply times out, which stops the run's use of the arm).

Fault injection (`inject`): a delay before the reply, garbage bytes instead of it, the
connection dropped when a command arrives (the request is lost with it), a motion fault
(the motion stops half way with a RAPID motion error: SERVER.mod's handler drops the
socket and RETRYs the motion for the next client; PICKFIRST_SEARCH.mod drops it without
RETRY), or a SERVER_BAD_MSG refusal; `logger_paused` stalls the logger stream. This
module imports no other pickfirst package but `sim`.

The stop channel (`stop_port`, rapid/PICKFIRST_STOP.mod): a client sends `stop #`; a
motion that runs stops where it is (MoveL answers as if done, SearchL with hit 0 and the
pose it stopped at), and the channel answers `stop 1` once the robot stands still.
Motions take the world's lock one physics step at a time, so a stop (and other devices
of the world) get in between; with `realtime` each step also takes its simulated time
on the wall clock, as a real robot's motion does.
"""
from __future__ import annotations

import datetime as _dt
import functools
import logging
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from sim.devices.abb_server_mod import (MAX_PARAMS, RAPID_STRING, SERVER_BAD_MSG, SERVER_OK, ParamsOverflow,
                                        compose_reply, num_to_str, parse_msg, str_part)
from sim.effector import slerp

log = logging.getLogger(__name__)

PING, MOVE_L, MOVE_ABS_J, GET_CARTESIAN, GET_JOINTS, GET_EXTERNAL_AXES = 0, 1, 2, 3, 4, 5
SET_TOOL, SET_WOBJ, SET_SPEED, SET_ZONE, SEARCH_L, CLOSE = 6, 7, 8, 9, 40, 99
BUFFER_ADD, BUFFER_CLEAR, BUFFER_LEN, BUFFER_EXECUTE = 30, 31, 32, 33
MOVE_EXTERNAL_AXES, CIRCLE_POINT, MOVE_C, ROBOT_INFO = 34, 35, 36, 98
MAX_BUFFER = 512  # SERVER.mod: CONST num MAX_BUFFER := 512;
NO_EXTERNAL_AXIS = 9e9  # RAPID's value of an external axis that is not there
ROBOT_INFO_FIELDS = ("EMULATED-0", "pickfirst-emulator", "IRB 120-3/0.6")  # serial*software*robot type
FAULT_KINDS = ("delay", "garbage", "disconnect", "motion_fault", "bad_msg")

# -- poses: (position, quaternion x, y, z, w), as pybullet ------------------------------------
def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def _qconj(q: np.ndarray) -> np.ndarray:
    return np.array([-q[0], -q[1], -q[2], q[3]])


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    return _qmul(_qmul(q, np.array([*v, 0.0])), _qconj(q))[:3]


def _compose(a: tuple, b: tuple) -> tuple:
    return a[0] + _rotate(a[1], b[0]), _qmul(a[1], b[1])


def _invert(a: tuple) -> tuple:
    qi = _qconj(a[1])
    return -_rotate(qi, a[0]), qi


def _frame_mm_wxyz(params: list[float]) -> tuple:
    """RAPID (mm, q1..q4 scalar first) -> (metres, xyzw), normalised."""
    q = np.array([params[4], params[5], params[6], params[3]], dtype=float)
    n = float(np.linalg.norm(q))
    if not np.isfinite(n) or n < 1e-6:
        raise ValueError("not a quaternion")
    return np.asarray(params[:3], dtype=float) / 1000.0, q / n


IDENTITY = (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))


def _frame_m_xyzw(frame) -> tuple:
    """A deployment's frame [x, y, z, qx, qy, qz, qw] (metres) -> (metres, xyzw), normalised."""
    v = np.asarray(list(frame), dtype=float)
    return v[:3], v[3:] / np.linalg.norm(v[3:])


@dataclass
class _Fault:
    kind: str
    code: int | None
    count: int
    seconds: float
    data: bytes


@dataclass(frozen=True)
class _Stopped:
    """Where a stopped motion left the tool (the fields of a MoveOutcome the replies use)."""

    position: np.ndarray
    orientation: np.ndarray
    hit: bool


_Step = Callable[[socket.socket], None]  # what main's handler RETRYs, run on the next client's socket


class _Relisten(Exception):
    """Close the client socket and wait for the next client, then run `retry` on it (main's
    ERROR handler: every case ends in RETRY) or, if None, go on with the next SocketReceive
    (a RETRY of the receive itself, and CASE 99, which re-listens without the handler)."""

    def __init__(self, why: str, retry: _Step | None = None) -> None:
        super().__init__(why)
        self.why, self.retry = why, retry


class _RapidError(Exception):
    """A RAPID error in a CASE body that reaches main's handler; `resume` is what its RETRY
    executes: the failed instruction again, then the rest of the CASE -> (ok, addString)."""

    def __init__(self, why: str, resume: Callable[[], tuple[int, str]]) -> None:
        super().__init__(why)
        self.why, self.resume = why, resume


class _MotionFault(Exception):
    """A motion instruction failed (an injected fault, a speed that is none, no circle)."""


class _Shutdown(Exception):
    """The emulator is stopping."""


def _close(sock: socket.socket) -> None:
    try:
        sock.close()
    except OSError:
        pass


def _rotate_about(axis: np.ndarray, v: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: `v` turned by `angle` about the unit `axis`."""
    return v * np.cos(angle) + np.cross(axis, v) * np.sin(angle) + axis * np.dot(axis, v) * (1 - np.cos(angle))


def _arc_points(start: np.ndarray, via: np.ndarray, end: np.ndarray, step: float = 0.005) -> list[np.ndarray] | None:
    """Points every `step` metres (at least 8) along the circle from `start` through `via` to
    `end`, ending at `end`; None if the three points are on one line (no circle)."""
    a, b = via - start, end - start
    normal = np.cross(a, b)
    nn = float(np.dot(normal, normal))
    if nn < 1e-12:
        return None
    centre = start + (np.dot(a, a) * np.cross(b, normal) + np.dot(b, b) * np.cross(normal, a)) / (2.0 * nn)
    axis = normal / np.sqrt(nn)
    r0, r_end = start - centre, end - centre
    sweep = float(np.arctan2(np.dot(axis, np.cross(r0, r_end)), np.dot(r0, r_end))) % (2 * np.pi)
    radius = float(np.linalg.norm(r0))
    n = max(8, int(np.ceil(sweep * radius / step)))
    return [centre + _rotate_about(axis, r0, sweep * k / n) for k in range(1, n)] + [end.copy()]


class AbbServerEmulator:
    """SERVER.mod on `port` and LOGGER.mod on `logger_port` (0: ephemeral), on 127.0.0.1 by default.

    `search_raises`: model rapid/PICKFIRST_SEARCH.mod as it was before issue #15 (motion errors
    RAISEd to SERVER.mod, whose handler RETRYs the SearchL for the next client), for tests that
    show why the module no longer does."""

    def __init__(self, world: Any, lock: threading.RLock | None = None, host: str = "127.0.0.1", port: int = 0,
                 logger_port: int | None = 0, logger_period: float = 0.1, name: str = "abb-emulator",
                 stop_port: int | None = None, realtime: bool = False, search_raises: bool = False,
                 tools: dict[str, list[float]] | None = None) -> None:
        self.world = world
        self.lock = lock or threading.RLock()
        self.host, self._want_port = host, int(port)
        self._want_logger_port = None if logger_port is None else int(logger_port)
        self.logger_period = float(logger_period)
        self.name = name
        self.port = 0
        self.logger_port = 0
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._servers: list[socket.socket] = []
        self._faults: list[_Fault] = []
        self._faults_lock = threading.Lock()
        self._client: socket.socket | None = None
        # controller state (SERVER.mod Initialize: tool0, wobj0, v100, z0)
        self.tool = IDENTITY
        self.wobj = IDENTITY
        self.physical_tool = IDENTITY  # the active sim tool's TCP in the flange frame
        # the world's tools by their TCP in the flange frame ([x, y, z, qx, qy, qz, qw], metres): a
        # set tool (code 6) naming one of them makes it the world's tool, as a cell's flip or stand would
        self.tools = {name: _frame_m_xyzw(frame) for name, frame in (tools or {}).items()}
        if self.tools:
            self.physical_tool = self.tools.get(getattr(world, "tool", ""), IDENTITY)
        self.speed_mm_s = 100.0
        self.v_ori = 50.0
        self.v_leax, self.v_reax = 0.0, 0.0
        self.zone = (False, 0.3, 0.3, 0.03)
        self.joints = [0.0, 0.0, 0.0, 0.0, 90.0, 0.0]
        self.external_axes = [NO_EXTERNAL_AXIS] * 6  # externalAxis (= jointsTarget.extax)
        self.buffer: list[tuple[list[float], float]] = []  # bufferTargets{1..BUFFER_POS}, bufferSpeeds
        self.circle_point = [0.0] * 7  # circPoint: RAPID's initial robtarget until code 35 sets it
        self.search_raises = bool(search_raises)  # True: PICKFIRST_SEARCH.mod before issue #15
        # ParseMsg's globals, kept from one message to the next as in SERVER.mod
        self._code: float = 0.0
        self._params: tuple[float, ...] = (0.0,) * MAX_PARAMS
        self.received: list[bytes] = []  # every SocketReceive, for tests
        self.logger_paused = threading.Event()  # set: the logger sends nothing (its data go stale)
        self.connections = 0
        self._clock0 = time.monotonic()
        self._want_stop_port = None if stop_port is None else int(stop_port)
        self.stop_port = 0
        self.realtime = bool(realtime)
        self._halt = threading.Event()  # a stop asked for the running motion
        self._moving = threading.Event()
        self.stops = 0  # motions stopped through the stop channel, for tests
        self._stopped_last = False  # the last `_run` ended by a stop (not by the routine's end)

    # -- life --------------------------------------------------------------------------
    def start(self) -> "AbbServerEmulator":
        motion = self._listen(self._want_port)
        self.port = motion.getsockname()[1]
        self._spawn(self._serve_motion, motion, "motion")
        if self._want_logger_port is not None:
            logger = self._listen(self._want_logger_port)
            self.logger_port = logger.getsockname()[1]
            self._spawn(self._serve_logger, logger, "logger")
        if self._want_stop_port is not None:
            stopper = self._listen(self._want_stop_port)
            self.stop_port = stopper.getsockname()[1]
            self._spawn(self._serve_stop, stopper, "stop")
        return self

    def _listen(self, port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((self.host, port))
        except OSError:
            s.close()
            raise
        s.listen(1)
        s.settimeout(0.1)
        self._servers.append(s)
        return s

    def _spawn(self, target, server: socket.socket, what: str) -> None:
        t = threading.Thread(target=target, args=(server,), name=f"{self.name}-{what}", daemon=True)
        t.start()
        self._threads.append(t)

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        for s in self._servers:
            try:
                s.close()
            except OSError:
                pass
        self._threads.clear()
        self._servers.clear()

    def __enter__(self) -> "AbbServerEmulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- faults ------------------------------------------------------------------------
    def inject(self, kind: str, code: int | None = None, count: int = 1, seconds: float = 0.0,
               data: bytes = b"\xff\xfe garbage \x00") -> None:
        """Arm a fault for the next `count` commands of `code` (any code if None)."""
        if kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault {kind!r}; expected one of {', '.join(FAULT_KINDS)}")
        with self._faults_lock:
            self._faults.append(_Fault(kind, code, int(count), float(seconds), bytes(data)))

    def clear_faults(self) -> None:
        with self._faults_lock:
            self._faults.clear()

    def _take_fault(self, code: int | None) -> _Fault | None:
        with self._faults_lock:
            for f in self._faults:
                if f.code is None or f.code == code:
                    f.count -= 1
                    if f.count <= 0:
                        self._faults.remove(f)
                    return f
        return None

    # -- the motion server: SERVER.mod's main ------------------------------------------------
    def _clients(self, server: socket.socket):
        """Each connection the server accepts, one at a time, until the emulator stops."""
        while not self._stop.is_set():
            try:
                client, _ = server.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            yield client

    def _accept(self, clients) -> socket.socket | None:
        """ServerCreateAndConnect: wait for the next client (None once the emulator stops)."""
        client = next(clients, None)
        if client is not None:
            self.connections += 1
            client.settimeout(0.1)
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._client = client
        return client

    def _serve_motion(self, server: socket.socket) -> None:
        """main's server loop and its ERROR (LONG_JMP_ALL_ERR) handler: on an error the handler
        closes the sockets, waits for the next client and RETRYs the instruction that failed
        (then the rest of the loop body) on the new connection."""
        clients = self._clients(server)
        client = self._accept(clients)
        retry: _Step | None = None
        while client is not None:
            try:
                if retry is None:
                    self._serve_request(client)
                else:
                    step, retry = retry, None
                    step(client)
            except _Relisten as again:
                log.debug("%s: %s; listening again", self.name, again)
                retry = again.retry
                _close(client)
                client = self._accept(clients)
            except _Shutdown:
                break
        if client is not None:
            _close(client)
        self._client = None

    def _socket_receive(self, client: socket.socket) -> bytes:
        """SocketReceive clientSocket \\Str:=receivedString: what has arrived, at most 80 bytes
        (a RAPID string); a closed socket is ERR_SOCK_CLOSED, whose handler RETRYs the receive
        on the next connection."""
        while True:
            if self._stop.is_set():
                raise _Shutdown()
            try:
                chunk = client.recv(RAPID_STRING)
            except socket.timeout:
                continue
            except OSError as exc:
                raise _Relisten(f"SocketReceive: {exc}") from None
            if not chunk:
                raise _Relisten("SocketReceive: the client closed the connection (ERR_SOCK_CLOSED)")
            return chunk

    def _serve_request(self, client: socket.socket) -> None:
        """One pass of main's WHILE TRUE loop: receive, ParseMsg, TEST instructionCode, reply."""
        raw = self._socket_receive(client)
        self.received.append(raw)
        self._parse_and_run(client, raw.decode("latin-1"))

    def _parse_and_run(self, client: socket.socket, msg: str) -> None:
        try:
            parsed = parse_msg(msg, self._code, self._params)
        except ParamsOverflow as overflow:
            self._code, self._params = overflow.parsed.code, overflow.parsed.params
            # RETRY re-runs ParseMsg on the same receivedString: it fails again, on every client
            raise _Relisten(str(overflow), retry=lambda c: self._parse_and_run(c, msg)) from None
        code = int(parsed.code) if float(parsed.code).is_integer() else None
        fault = self._take_fault(code)
        if fault is not None and fault.kind == "disconnect":  # as if it never arrived: ParseMsg's globals stay
            raise _Relisten("injected disconnect: the request is lost with the connection")
        self._code, self._params = parsed.code, parsed.params
        if fault is not None and fault.kind == "bad_msg":
            self._send_reply(client, compose_reply(parsed.code, SERVER_BAD_MSG, ""), fault)
            return
        case = self._cases.get(code) if code is not None else None
        motion_fault = fault is not None and fault.kind == "motion_fault"
        self._complete(client, parsed.code, lambda: self._run_case(case, parsed.n_params, motion_fault), fault)

    @staticmethod
    def _run_case(case, n_params: int, motion_fault: bool) -> tuple[int, str]:
        if case is None:
            return SERVER_BAD_MSG, ""  # DEFAULT: "SERVER: Illegal instruction code"
        return case(n_params, motion_fault)

    def _complete(self, client: socket.socket, code: float, run: Callable[[], tuple[int, str]],
                  fault: _Fault | None = None) -> None:
        """Run a CASE body (`run` -> ok, addString) and send the reply. A RAPID error in it reaches
        main's handler: RETRY runs the failed instruction again (`resume`) once the next client
        connects, and the reply goes to that client (the handler sets reconnected := FALSE)."""
        try:
            ok, add = run()
        except _RapidError as err:
            resume = err.resume  # (the except block unbinds `err`)
            raise _Relisten(err.why, retry=lambda c: self._complete(c, code, resume)) from None
        self._send_reply(client, compose_reply(code, ok, add), fault)

    def _send_reply(self, client: socket.socket, text: str, fault: _Fault | None = None) -> None:
        """IF SocketGetStatus(clientSocket) = SOCKET_CONNECTED THEN SocketSend: nothing on a
        socket closed while serving (PICKFIRST_SEARCH.mod closes it on a motion error); a send
        that fails (the client reset the connection) is ERR_SOCK_CLOSED, whose RETRY sends the
        same reply as the next connection's first bytes."""
        if client.fileno() < 0:
            return
        if fault is not None and fault.kind == "delay":
            time.sleep(fault.seconds)
        data = fault.data if fault is not None and fault.kind == "garbage" else text.encode("latin-1")
        self._socket_send(client, data)

    def _socket_send(self, client: socket.socket, data: bytes) -> None:
        try:
            client.sendall(data)
        except OSError as exc:
            raise _Relisten(f"SocketSend: {exc}", retry=lambda c: self._socket_send(c, data)) from None

    # -- TEST instructionCode: one method per CASE, (nParams, motion fault) -> (ok, addString) ----
    @functools.cached_property
    def _cases(self) -> dict[int, Callable[[int, bool], tuple[int, str]]]:
        return {PING: self._case_ping, MOVE_L: self._case_move_l, MOVE_ABS_J: self._case_move_abs_j,
                GET_CARTESIAN: self._case_get_cartesian, GET_JOINTS: self._case_get_joints,
                GET_EXTERNAL_AXES: self._case_get_external_axes, SET_TOOL: self._case_set_tool,
                SET_WOBJ: self._case_set_wobj, SET_SPEED: self._case_set_speed, SET_ZONE: self._case_set_zone,
                BUFFER_ADD: self._case_buffer_add, BUFFER_CLEAR: self._case_buffer_clear,
                BUFFER_LEN: self._case_buffer_len, BUFFER_EXECUTE: self._case_buffer_execute,
                MOVE_EXTERNAL_AXES: self._case_move_external_axes, CIRCLE_POINT: self._case_circle_point,
                MOVE_C: self._case_move_c, SEARCH_L: self._case_search, ROBOT_INFO: self._case_robot_info,
                CLOSE: self._case_close}

    def _p(self, n: int) -> list[float]:
        return list(self._params[:n])

    def _case_ping(self, n: int, fault: bool) -> tuple[int, str]:
        return (SERVER_OK if n == 0 else SERVER_BAD_MSG), ""

    def _case_move_l(self, n: int, fault: bool) -> tuple[int, str]:
        if n != 7:
            return SERVER_BAD_MSG, ""
        return self._move_l(self._p(7), self.speed_mm_s, fault)

    def _move_l(self, target: list[float], speed: float, fault: bool = False) -> tuple[int, str]:
        """MoveL cartesianTarget, currentSpeed, currentZone, currentTool \\WObj:=currentWobj;
        RETRY after an error runs the same MoveL again, from wherever the robot stopped."""
        try:
            tcp = self._tcp_for(target)
        except ValueError:
            return SERVER_BAD_MSG, ""
        try:
            self._drive(tcp, speed, guarded=False, fault=fault)
        except _MotionFault as exc:
            raise _RapidError(f"MoveL: {exc}", lambda: self._move_l(target, speed)) from None
        return SERVER_OK, ""

    def _case_move_abs_j(self, n: int, fault: bool) -> tuple[int, str]:
        if n != 6:
            return SERVER_BAD_MSG, ""
        return self._move_abs_j(self._p(6), fault)

    def _move_abs_j(self, joints: list[float], fault: bool = False) -> tuple[int, str]:
        """MoveAbsJ: the floating tool has no kinematic chain, so joint targets are recorded
        (code 4 reports them), not executed; an injected fault is the RAPID error all the same."""
        if fault:
            raise _RapidError("MoveAbsJ: injected motion fault", lambda: self._move_abs_j(joints))
        self.joints = list(joints)
        return SERVER_OK, ""

    def _case_get_cartesian(self, n: int, fault: bool) -> tuple[int, str]:
        if n != 0:
            return SERVER_BAD_MSG, ""
        pos, q = self._reported()
        return SERVER_OK, " ".join(num_to_str(v, 2) for v in pos) + " " + " ".join(num_to_str(v, 3) for v in q)

    def _case_get_joints(self, n: int, fault: bool) -> tuple[int, str]:
        if n != 0:
            return SERVER_BAD_MSG, ""
        return SERVER_OK, " ".join(num_to_str(v, 2) for v in self.joints)

    def _case_get_external_axes(self, n: int, fault: bool) -> tuple[int, str]:
        """CASE 5: StrPart(NumToStr(jointsTarget.extax.eax_a,2),1,8) and so on: each value cut
        to its first 8 characters (9E9, an axis that is not there, reads "90000000")."""
        if n != 0:
            return SERVER_BAD_MSG, ""
        return SERVER_OK, " ".join(str_part(num_to_str(v, 2), 1, 8) for v in self.external_axes)

    def _case_set_tool(self, n: int, fault: bool) -> tuple[int, str]:
        if n != 7:
            return SERVER_BAD_MSG, ""
        try:
            self.tool = _frame_mm_wxyz(self._p(7))
        except ValueError:
            return SERVER_BAD_MSG, ""
        if not self._follow_tool():
            return SERVER_BAD_MSG, ""  # the emulated cell cannot change tools now: say so, not "6 1"
        return SERVER_OK, ""

    def _follow_tool(self) -> bool:
        """The emulated cell's tool change: the world's tool whose TCP is the one just set
        becomes the one the arm moves (the paper's cell flips its cup; a stand swaps tools)."""
        for name, frame in self.tools.items():
            if np.allclose(frame[0], self.tool[0], atol=5e-5) and \
                    min(np.abs(frame[1] - self.tool[1]).max(), np.abs(frame[1] + self.tool[1]).max()) < 1e-4:
                if getattr(self.world, "tool", name) != name:
                    try:
                        self._run(self.world.set_tool_steps(name))
                    except RuntimeError as exc:  # holding something: the change would drop it
                        log.warning("%s: no tool change to %s: %s", self.name, name, exc)
                        return False
                self.physical_tool = frame
                return True
        return True

    def _case_set_wobj(self, n: int, fault: bool) -> tuple[int, str]:
        if n != 7:
            return SERVER_BAD_MSG, ""
        try:
            self.wobj = _frame_mm_wxyz(self._p(7))
        except ValueError:
            return SERVER_BAD_MSG, ""
        return SERVER_OK, ""

    def _case_set_speed(self, n: int, fault: bool) -> tuple[int, str]:
        """CASE 8: four values (v_tcp, v_ori, v_leax, v_reax) or two (v_tcp, v_ori), assigned as
        they are: SERVER.mod checks only their count."""
        if n not in (4, 2):
            return SERVER_BAD_MSG, ""
        values = self._p(n)
        self.speed_mm_s, self.v_ori = values[0], values[1]
        if n == 4:
            self.v_leax, self.v_reax = values[2], values[3]
        return SERVER_OK, ""

    def _case_set_zone(self, n: int, fault: bool) -> tuple[int, str]:
        if n != 4:
            return SERVER_BAD_MSG, ""
        finep, *zone = self._p(4)
        self.zone = (True, 0.0, 0.0, 0.0) if finep == 1 else (False, *zone)  # type: ignore[assignment]
        return SERVER_OK, ""

    def _case_buffer_add(self, n: int, fault: bool) -> tuple[int, str]:
        """CASE 30: append the target, with the current speed, while BUFFER_POS < MAX_BUFFER
        (a full buffer drops it and still answers ok)."""
        if n != 7:
            return SERVER_BAD_MSG, ""
        if len(self.buffer) < MAX_BUFFER:
            self.buffer.append((self._p(7), self.speed_mm_s))
        return SERVER_OK, ""

    def _case_buffer_clear(self, n: int, fault: bool) -> tuple[int, str]:
        if n != 0:
            return SERVER_BAD_MSG, ""
        self.buffer.clear()
        return SERVER_OK, ""

    def _case_buffer_len(self, n: int, fault: bool) -> tuple[int, str]:
        """CASE 32: addString := NumToStr(BUFFER_POS,2), e.g. "32 1 2.00" (abb.py's buffer_len
        reads int(float(data[2])))."""
        if n != 0:
            return SERVER_BAD_MSG, ""
        return SERVER_OK, num_to_str(len(self.buffer), 2)

    def _case_buffer_execute(self, n: int, fault: bool) -> tuple[int, str]:
        if n != 0:
            return SERVER_BAD_MSG, ""
        return self._run_buffer(0, fault)

    def _run_buffer(self, first: int, fault: bool = False) -> tuple[int, str]:
        """CASE 33: FOR i FROM 1 TO BUFFER_POS: MoveL bufferTargets{i}, bufferSpeeds{i}, ... in the
        current tool and work object. RETRY after an error in move i goes on from move i."""
        for i in range(first, len(self.buffer)):
            target, speed = self.buffer[i]
            try:
                tcp = self._tcp_for(target)
            except ValueError:
                return SERVER_BAD_MSG, ""
            try:
                self._drive(tcp, speed, guarded=False, fault=fault and i == first)
            except _MotionFault as exc:
                raise _RapidError(f"MoveL bufferTargets{{{i + 1}}}: {exc}",
                                  lambda i=i: self._run_buffer(i)) from None
        return SERVER_OK, ""

    def _case_move_external_axes(self, n: int, fault: bool) -> tuple[int, str]:
        """CASE 34: externalAxis := params; MoveAbsJ to the current joints with those external
        axes (the emulated cell has none to move: the values are recorded, code 5 reports them)."""
        if n != 6:
            return SERVER_BAD_MSG, ""
        self.external_axes = self._p(6)
        return self._move_abs_j(list(self.joints), fault)

    def _case_circle_point(self, n: int, fault: bool) -> tuple[int, str]:
        if n != 7:
            return SERVER_BAD_MSG, ""
        self.circle_point = self._p(7)
        return SERVER_OK, ""

    def _case_move_c(self, n: int, fault: bool) -> tuple[int, str]:
        """CASE 36: MoveC circPoint, cartesianTarget (circPoint as code 35 left it, all zeros if
        it never came: RAPID's initial robtarget)."""
        if n != 7:
            return SERVER_BAD_MSG, ""
        return self._move_c(list(self.circle_point), self._p(7), self.speed_mm_s, fault)

    def _move_c(self, via: list[float], target: list[float], speed: float, fault: bool = False) -> tuple[int, str]:
        try:
            via_tcp, tcp = self._tcp_for([*via[:3], *target[3:7]]), self._tcp_for(target)
        except ValueError:
            return SERVER_BAD_MSG, ""
        try:
            self._drive_arc(via_tcp[0], tcp, speed, fault)
        except _MotionFault as exc:
            raise _RapidError(f"MoveC: {exc}", lambda: self._move_c(via, target, speed)) from None
        return SERVER_OK, ""

    def _case_search(self, n: int, fault: bool) -> tuple[int, str]:
        """CASE 40 as docs/protocols/abb-rapid.md installs it: PickfirstSearch params, addString."""
        if n != 7:
            return SERVER_BAD_MSG, ""
        return self._pickfirst_search(self._p(7), fault)

    def _pickfirst_search(self, target: list[float], fault: bool = False) -> tuple[int, str]:
        """rapid/PICKFIRST_SEARCH.mod's PickfirstSearch: SearchL \\Stop on the contact input (the
        effector touching anything); reply "<hit> x y z q1 q2 q3 q4". A motion error: the module
        closes the client socket and returns (no reply, no RETRY); with `search_raises` (the module
        before issue #15) it RAISEs to SERVER.mod instead, whose RETRY runs this call again, a new
        SearchL to the same target, once the next client connects, and sends it the reply."""
        try:
            tcp = self._tcp_for(target)
        except ValueError:
            return SERVER_BAD_MSG, ""
        try:
            out = self._drive(tcp, self.speed_mm_s, guarded=True, fault=fault)
        except _MotionFault as exc:
            if self.search_raises:
                raise _RapidError(f"PickfirstSearch: {exc}", lambda: self._pickfirst_search(target)) from None
            log.debug("%s: PickfirstSearch: %s; closing the client socket", self.name, exc)
            if self._client is not None:
                _close(self._client)  # SocketClose clientSocket; RETURN
            return SERVER_OK, ""
        pos, q = self._reported()
        return SERVER_OK, f"{int(out.hit)} " + " ".join(num_to_str(v, 2) for v in pos) + " " + \
            " ".join(num_to_str(v, 4) for v in q)

    def _case_robot_info(self, n: int, fault: bool) -> tuple[int, str]:
        """CASE 98: GetSysInfo(\\SerialNo) + "*" + GetSysInfo(\\SWVersion) + "*" + GetSysInfo(\\RobotType)."""
        if n != 0:
            return SERVER_BAD_MSG, ""
        return SERVER_OK, "*".join(ROBOT_INFO_FIELDS)

    def _case_close(self, n: int, fault: bool) -> tuple[int, str]:
        """CASE 99: close both sockets and wait for the next client; reconnected := TRUE, so no reply."""
        if n != 0:
            return SERVER_BAD_MSG, ""
        raise _Relisten("CASE 99: the client closed the connection")

    # -- motion ------------------------------------------------------------------------------
    def _tcp_for(self, target: list[float]) -> tuple:
        """Where the effector's own TCP goes for a robtarget in the current work object and tool."""
        goal = _compose(self.wobj, _frame_mm_wxyz(target))
        return _compose(_compose(goal, _invert(self.tool)), self.physical_tool)

    def _drive(self, tcp: tuple, speed_mm_s: float, guarded: bool, fault: bool):
        """Drive the effector to `tcp` at `speed_mm_s`; an injected fault stops it half way and
        raises the RAPID motion error, as does a speed that is not positive (assumed to be an
        argument error the controller raises: SERVER.mod checks no value)."""
        if not speed_mm_s > 0:
            raise _MotionFault(f"v_tcp {speed_mm_s} mm/s is not a speed")
        with self.lock:
            position, orientation = self._tool_pose()
            goal_p, goal_q = tcp
        if fault:
            self._run(self._tool_steps(position + 0.5 * (goal_p - position), orientation,
                                       speed_mm_s / 1000.0, False))
            raise _MotionFault("injected motion fault")
        return self._run(self._tool_steps(goal_p, goal_q, speed_mm_s / 1000.0, guarded))

    def _tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The world's active tool's TCP (the cup's, or the jaws' when the world has them active)."""
        if getattr(self.world, "tool", "suction") == "suction" or not hasattr(self.world, "tool_pose"):
            e = self.world.effector
            return np.asarray(e.position, dtype=float).copy(), np.asarray(e.orientation, dtype=float).copy()
        pos, orn = self.world.tool_pose()
        return np.asarray(pos, dtype=float), np.asarray(orn, dtype=float)

    def _tool_steps(self, goal_p, goal_q, speed: float, guarded: bool):
        """The active tool along a straight line, a step routine ending in where it stopped."""
        if getattr(self.world, "tool", "suction") == "suction" or not hasattr(self.world, "move_tool_steps"):
            out = yield from self.world.effector.move_steps(goal_p, goal_q, speed, guarded, self.world.obstacles())
            return out
        hit, pos, orn, _ = yield from self.world.move_tool_steps(goal_p, goal_q, speed, guarded)
        return _Stopped(np.asarray(pos), np.asarray(orn), bool(hit))

    def _drive_arc(self, via: np.ndarray, tcp: tuple, speed_mm_s: float, fault: bool) -> None:
        """MoveC: along the circle through the start, `via` and the goal, in short straight steps,
        the orientation turning from the start's to the goal's; three points on one line have
        no circle (the controller's "circle uncertain" error)."""
        if not speed_mm_s > 0:
            raise _MotionFault(f"v_tcp {speed_mm_s} mm/s is not a speed")
        with self.lock:
            start_p, start_q = self._tool_pose()
        points = _arc_points(start_p, np.asarray(via, dtype=float), np.asarray(tcp[0], dtype=float))
        if points is None:
            raise _MotionFault("circle uncertain: the start, circle point and end are on one line")
        stop_at = len(points) // 2 if fault else len(points)
        for k, point in enumerate(points[:stop_at], start=1):
            q = slerp(start_q, np.asarray(tcp[1], dtype=float), k / len(points))
            if isinstance(self._run(self._tool_steps(point, q, speed_mm_s / 1000.0, False)), _Stopped) and \
                    self._stopped_last:
                return  # stopped through the stop channel: ClearPath dropped the rest of the circle
        if fault:
            raise _MotionFault("injected motion fault")

    def _run(self, steps):
        """Drive a step routine, a physics step at a time under the lock, until it ends or a
        stop arrives (then the tool stands where it is: a MoveOutcome of no hit)."""
        self._moving.set()
        self._stopped_last = False
        t0, passed = time.monotonic(), 0.0
        try:
            while True:
                if self._halt.is_set():
                    with self.lock:
                        steps.close()
                        self.stops += 1
                        self._stopped_last = True
                        return _Stopped(*self._tool_pose(), False)
                try:
                    with self.lock:
                        passed += next(steps)
                except StopIteration as done:
                    return done.value
                if self.realtime:
                    ahead = t0 + passed - time.monotonic()
                    if ahead > 0:
                        time.sleep(ahead)
        finally:
            self._moving.clear()

    # -- the stop channel ----------------------------------------------------------------
    def _serve_stop(self, server: socket.socket) -> None:
        for client in self._clients(server):
            client.settimeout(0.1)
            try:
                self._serve_stop_client(client)
            finally:
                client.close()

    def _serve_stop_client(self, client: socket.socket) -> None:
        buf = b""
        while not self._stop.is_set():
            try:
                chunk = client.recv(64)
            except socket.timeout:
                continue
            except OSError:
                return
            if not chunk:
                return
            buf += chunk
            while b"#" in buf:
                raw, _, buf = buf.partition(b"#")
                if raw.split() != [b"stop"]:
                    client.sendall(b"stop 0")
                    continue
                if self._moving.is_set():
                    self._halt.set()
                    deadline = time.monotonic() + 2.0
                    while self._moving.is_set() and time.monotonic() < deadline:
                        time.sleep(0.002)
                self._halt.clear()
                client.sendall(b"stop 1")

    def _reported(self) -> tuple[np.ndarray, np.ndarray]:
        """CRobT(\\Tool:=currentTool \\WObj:=currentWobj): mm and q1..q4."""
        tcp = self._tool_pose()
        flange = _compose(tcp, _invert(self.physical_tool))
        pose = _compose(_invert(self.wobj), _compose(flange, self.tool))
        p, q = pose
        if q[3] < 0:
            q = -q
        return p * 1000.0, np.array([q[3], q[0], q[1], q[2]])

    # -- the logger ------------------------------------------------------------------------
    def _serve_logger(self, server: socket.socket) -> None:
        for client in self._clients(server):
            now = _dt.datetime.now()
            date, clock_time = now.strftime("%Y-%m-%d"), now.strftime("%H:%M:%S")
            try:
                while not self._stop.is_set():
                    if self.logger_paused.is_set():
                        self._stop.wait(self.logger_period)
                        continue
                    t = time.monotonic() - self._clock0
                    pos, q = self._reported()
                    cart = f"# 0 {date} {clock_time} {t:.2f} " + " ".join(f"{v:.1f}" for v in pos) + " " + \
                        " ".join(f"{v:.3f}" for v in q)
                    client.sendall(cart.encode("ascii"))
                    self._stop.wait(self.logger_period)
                    joints = f"# 1 {date} {clock_time} {t:.2f} " + " ".join(f"{v:.2f}" for v in self.joints)
                    client.sendall(joints.encode("ascii"))
                    self._stop.wait(self.logger_period)
            except OSError:
                pass  # the client went away: LOGGER.mod's handler listens again
            finally:
                client.close()
