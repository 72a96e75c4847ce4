"""Operator control of a running task: pause, resume, a graceful stop, and the
acknowledgement a protective stop waits for.

Two ways in, both read by the runner between ticks:

- **the control file** `runs/<id>/control`: `pickfirst control RUN_DIR pause|resume|stop`
  writes one word to it (atomically: a temporary file renamed over it). The runner looks
  at the file's modification stamp every tick (one `stat`), and reads it when it changed.
  Any process that can write the run directory can steer the run; nothing listens on a
  port.
- **signals**: the first Ctrl-C (SIGINT) or SIGTERM asks for the graceful stop; a second
  one stops at once (KeyboardInterrupt), and the summary says what may be lost.

A graceful stop is the tree's wind-down branch (trees/wind_down.py): the running attempt
is halted, what the tool holds is put back where it came from, and the run ends with its
trace, summary and state written. Pause holds the tree between two ticks: in sim nothing
moves while paused; on a real cell an action already sent to a device finishes its stroke
first (stop, not pause, halts a motion mid-way).

`ack` acknowledges a latched protective stop (a collision, an emergency stop: see
trees/recovery.py): after a person has looked at the cell, the recovery reconnects the
arm and the task goes on. An `ack` while nothing is latched is kept for nothing: each
latch needs an acknowledgement written after it.
"""
from __future__ import annotations

import os
import signal
import threading
from pathlib import Path
from typing import Any

CONTROL_FILE = "control"
COMMANDS = ("pause", "resume", "stop", "ack")


class ControlError(ValueError):
    """A control command that cannot be delivered (no such run, not a command)."""


def send(run_dir: Path, command: str) -> Path:
    """Write `command` to a run's control file; returns the file."""
    if command not in COMMANDS:
        raise ControlError(f"unknown command {command!r}; commands are {', '.join(COMMANDS)}")
    run_dir = Path(run_dir)
    if not (run_dir / "trace.jsonl").is_file():
        raise ControlError(f"{run_dir} is not a run directory (it has no trace.jsonl)")
    if (run_dir / "summary.json").is_file():
        raise ControlError(f"the run in {run_dir} has ended (it has a summary.json)")
    target = run_dir / CONTROL_FILE
    tmp = run_dir / f".{CONTROL_FILE}.{os.getpid()}"
    try:
        tmp.write_text(command + "\n", encoding="utf-8")
        os.replace(tmp, target)
    except OSError as exc:
        raise ControlError(f"cannot write {target}: {exc.strerror or exc}") from exc
    return target


class RunControl:
    """What the operator has asked for so far: `paused`, and `stop` (why, or None)."""

    def __init__(self, run_dir: Path | None) -> None:
        self.path = None if run_dir is None else Path(run_dir) / CONTROL_FILE
        self.paused = False
        self.stop: str | None = None
        self.acks = 0  # acknowledgements received (a latched protective stop waits for the next)
        self._stamp: int | None = None
        self._signals = 0
        self._saved: dict[int, Any] = {}

    def poll(self) -> str | None:
        """Read the control file if it changed; returns the new command, if any."""
        if self.path is None:
            return None
        try:
            stamp = self.path.stat().st_mtime_ns
        except OSError:
            return None
        if stamp == self._stamp:
            return None
        self._stamp = stamp
        try:
            command = self.path.read_text(encoding="utf-8").strip()
        except OSError:
            return None
        if command == "pause":
            self.paused = True
        elif command == "resume":
            self.paused = False
        elif command == "stop":
            self.stop = self.stop or "control file"
        elif command == "ack":
            self.acks += 1
        else:
            return None
        return command

    def observe(self, kind: str, data: dict[str, Any]) -> None:
        """Every event of the run, as it happens (a control that reacts to them overrides it)."""

    # -- signals ------------------------------------------------------------------
    def install_signals(self) -> None:
        """First SIGINT/SIGTERM: graceful stop; second: KeyboardInterrupt. Main thread only."""
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._saved[sig] = signal.signal(sig, self._on_signal)

    def restore_signals(self) -> None:
        for sig, handler in self._saved.items():
            signal.signal(sig, handler)
        self._saved.clear()

    def _on_signal(self, signum: int, frame: Any) -> None:
        self._signals += 1
        if self._signals >= 2:
            raise KeyboardInterrupt
        self.stop = self.stop or ("Ctrl-C" if signum == signal.SIGINT else "SIGTERM")
        self.paused = False
