"""`pickfirst control`: pause, resume or stop a run that is going on.

    pickfirst control RUN_DIR pause|resume|stop|ack

Writes the command to the run's control file (executive/control.py), which the run
reads between two ticks. `stop` is the graceful stop: the running attempt is halted,
what the tool holds is put back where it came from, and the run ends with its trace and
summary written. A directory that is not a running run is one line and exit status 2.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from executive.control import COMMANDS, ControlError, send

EXIT_USAGE = 2


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("control", help="pause, resume or stop a running run")
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="the run's directory (printed when it starts)")
    p.add_argument("command", choices=COMMANDS, help="pause: hold between ticks; resume; stop: end gracefully; "
                   "ack: acknowledge a latched protective stop (a collision, an e-stop) after looking at the cell")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        path = send(args.run_dir, args.command)
    except ControlError as exc:
        print(f"pickfirst control: {exc}", file=sys.stderr)
        return EXIT_USAGE
    print(f"pickfirst control: {args.command} written to {path}")
    return 0
