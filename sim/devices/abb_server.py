"""An emulated ABB controller running open_abb's SERVER.mod and LOGGER.mod, on the pybullet cell.

It speaks the same bytes over TCP as the real server (see docs/protocols/abb-rapid.md):
requests "<code> <params> #", replies "<code> <ok> <data>", the logger's "# 0 ..." /
"# 1 ..." records on a second port, and pickfirst's extension code 40 (SearchL: a
guarded move that stops when the contact input rises, as rapid/PICKFIRST_SEARCH.mod).
Motions drive the world's floating effector at the commanded TCP speed, so simulated
time advances as the real move would take.

Threads and the world: the server runs in its own thread and moves `world.effector`,
which (like all of pybullet) is not thread-safe. Every access it makes to the world
happens under `lock`; other emulators started on the same world must take the same
lock (`hal.backends.emulation` passes `sim.devices.sim_models.world_lock(world)`, the
one the serial/CAN emulators' models take). The sim backends of
the same deployment run in the caller's thread and take no lock: they are safe only
because the caller waits for the reply while a motion runs (it always does, unless a
reply times out, which stops the run's use of the arm).

Fault injection (`inject`): a delay before the reply, garbage bytes instead of it, the
connection dropped when a command arrives (mid-command), a motion fault (the motion
stops half way and the socket is dropped, as SERVER.mod's error handler does), or a
SERVER_BAD_MSG refusal; `logger_paused` stalls the logger stream. This module imports no other pickfirst package but `sim`.

The stop channel (`stop_port`, rapid/PICKFIRST_STOP.mod): a client sends `stop #`; a
motion that runs stops where it is (MoveL answers as if done, SearchL with hit 0 and the
pose it stopped at), and the channel answers `stop 1` once the robot stands still.
Motions take the world's lock one physics step at a time, so a stop (and other devices
of the world) get in between; with `realtime` each step also takes its simulated time
on the wall clock, as a real robot's motion does.
"""
from __future__ import annotations

import datetime as _dt
import logging
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

PING, MOVE_L, MOVE_ABS_J, GET_CARTESIAN, GET_JOINTS = 0, 1, 2, 3, 4
SET_TOOL, SET_WOBJ, SET_SPEED, SET_ZONE, SEARCH_L, CLOSE = 6, 7, 8, 9, 40, 99
PARAMS = {PING: (0,), MOVE_L: (7,), MOVE_ABS_J: (6,), GET_CARTESIAN: (0,), GET_JOINTS: (0,), SET_TOOL: (7,),
          SET_WOBJ: (7,), SET_SPEED: (4, 2), SET_ZONE: (4,), SEARCH_L: (7,), CLOSE: (0,)}
MOTIONS = (MOVE_L, MOVE_ABS_J, SEARCH_L)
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


class AbbServerEmulator:
    """SERVER.mod on `port` and LOGGER.mod on `logger_port` (0: ephemeral), on 127.0.0.1 by default."""

    def __init__(self, world: Any, lock: threading.RLock | None = None, host: str = "127.0.0.1", port: int = 0,
                 logger_port: int | None = 0, logger_period: float = 0.1, name: str = "abb-emulator",
                 stop_port: int | None = None, realtime: bool = False) -> None:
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
        self.physical_tool = IDENTITY  # the effector's TCP in the flange frame
        self.speed_mm_s = 100.0
        self.v_ori = 50.0
        self.zone = (False, 0.3, 0.3, 0.03)
        self.joints = [0.0, 0.0, 0.0, 0.0, 90.0, 0.0]
        self.received: list[bytes] = []  # every request, for tests
        self.logger_paused = threading.Event()  # set: the logger sends nothing (its data go stale)
        self.connections = 0
        self._clock0 = time.monotonic()
        self._want_stop_port = None if stop_port is None else int(stop_port)
        self.stop_port = 0
        self.realtime = bool(realtime)
        self._halt = threading.Event()  # a stop asked for the running motion
        self._moving = threading.Event()
        self.stops = 0  # motions stopped through the stop channel, for tests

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

    def _take_fault(self, code: int) -> _Fault | None:
        with self._faults_lock:
            for f in self._faults:
                if f.code is None or f.code == code:
                    f.count -= 1
                    if f.count <= 0:
                        self._faults.remove(f)
                    return f
        return None

    # -- the motion server ---------------------------------------------------------------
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

    def _serve_motion(self, server: socket.socket) -> None:
        for client in self._clients(server):
            self.connections += 1
            client.settimeout(0.1)
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._client = client
            try:
                self._serve_client(client)
            finally:
                try:
                    client.close()
                except OSError:
                    pass
                self._client = None

    def _serve_client(self, client: socket.socket) -> None:
        buf = b""
        last_code = 0
        while not self._stop.is_set():
            while b"#" not in buf:
                if len(buf) > 1024:
                    buf = b""  # SocketReceive reads at most 1024 bytes; a message never gets this long
                try:
                    chunk = client.recv(1024)
                except socket.timeout:
                    if self._stop.is_set():
                        return
                    continue
                except OSError:
                    return
                if not chunk:
                    return  # the client closed: listen again (SERVER.mod's ERR_SOCK_CLOSED handler)
                buf += chunk
            raw, _, buf = buf.partition(b"#")
            self.received.append(raw + b"#")
            code, params = self._parse(raw, last_code)
            last_code = code
            fault = self._take_fault(code)
            if fault is not None and fault.kind == "disconnect":
                return  # dropped mid-command: nothing executed, no reply
            if code == CLOSE and params == []:
                return  # SERVER.mod closes and listens again; no reply
            if fault is not None and fault.kind == "bad_msg":
                ok, data = 0, ""
            else:
                ok, data = self._execute(code, params, motion_fault=fault is not None and fault.kind == "motion_fault")
            if ok is None:
                return  # motion fault: the error handler closed the socket
            reply = f"{code} {ok} {data}".encode("ascii")
            if fault is not None and fault.kind == "delay":
                time.sleep(fault.seconds)
            if fault is not None and fault.kind == "garbage":
                reply = fault.data
            try:
                client.sendall(reply)
            except OSError:
                return

    @staticmethod
    def _parse(raw: bytes, last_code: int) -> tuple[int, list[float] | None]:
        """ParseMsg: the code, then numbers up to '#'; None params if the message is corrupt."""
        try:
            tokens = raw.decode("ascii").split()
            code = int(float(tokens[0]))
        except (UnicodeDecodeError, ValueError, IndexError, OverflowError):
            return last_code, None
        try:
            params = [float(t) for t in tokens[1:]]
        except ValueError:
            return code, None
        if not all(np.isfinite(params)):
            return code, None
        return code, params

    def _execute(self, code: int, params: list[float] | None, motion_fault: bool = False) -> tuple[int | None, str]:
        if params is None or code not in PARAMS or len(params) not in PARAMS[code]:
            return 0, ""
        try:
            if code == PING:
                return 1, ""
            if code in (MOVE_L, SEARCH_L):
                target = _compose(self.wobj, _frame_mm_wxyz(params))
                tcp = _compose(_compose(target, _invert(self.tool)), self.physical_tool)
                out = self._move(tcp, guarded=code == SEARCH_L, fault=motion_fault)
                if out is None:
                    return None, ""
                if code == MOVE_L:
                    return 1, ""
                pos, q = self._reported()
                return 1, f"{int(out.hit)} " + " ".join(f"{v:.2f}" for v in pos) + " " + \
                    " ".join(f"{v:.4f}" for v in q)
            if code == MOVE_ABS_J:
                # the floating tool has no kinematic chain: joint targets are recorded, not executed
                self.joints = list(params)
                return 1, ""
            if code == GET_CARTESIAN:
                pos, q = self._reported()
                return 1, " ".join(f"{v:.2f}" for v in pos) + " " + " ".join(f"{v:.3f}" for v in q)
            if code == GET_JOINTS:
                return 1, " ".join(f"{v:.2f}" for v in self.joints)
            if code == SET_TOOL:
                self.tool = _frame_mm_wxyz(params)
                return 1, ""
            if code == SET_WOBJ:
                self.wobj = _frame_mm_wxyz(params)
                return 1, ""
            if code == SET_SPEED:
                if not params[0] > 0:
                    return 0, ""
                self.speed_mm_s, self.v_ori = params[0], params[1]
                return 1, ""
            if code == SET_ZONE:
                self.zone = (params[0] == 1, *params[1:])  # type: ignore[assignment]
                return 1, ""
        except ValueError:
            return 0, ""
        return 0, ""

    def _move(self, tcp: tuple, guarded: bool, fault: bool):
        with self.lock:
            e = self.world.effector
            goal_p, goal_q = tcp
            obstacles = self.world.obstacles()
        if fault:  # stop half way, then the error handler drops the socket
            self._run(e.move_steps(e.position + 0.5 * (goal_p - e.position), e.orientation,
                                   self.speed_mm_s / 1000.0, False, obstacles))
            return None
        return self._run(e.move_steps(goal_p, goal_q, self.speed_mm_s / 1000.0, guarded, obstacles))

    def _run(self, steps):
        """Drive a step routine, a physics step at a time under the lock, until it ends or a
        stop arrives (then the tool stands where it is: a MoveOutcome of no hit)."""
        self._moving.set()
        t0, passed = time.monotonic(), 0.0
        try:
            while True:
                if self._halt.is_set():
                    with self.lock:
                        steps.close()
                        e = self.world.effector
                        self.stops += 1
                        return _Stopped(e.position.copy(), e.orientation.copy(), False)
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
        e = self.world.effector
        tcp = (np.asarray(e.position, dtype=float), np.asarray(e.orientation, dtype=float))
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
