"""`pickfirst`: the command line.

    pickfirst run [--deployment FILE] [--seed N] [--objects N] [--budget SECONDS]
    pickfirst control RUN_DIR pause|resume|stop|ack

A bad deployment ends with one line naming the file, the key and what was expected,
and exit status 2; nothing is started. A device that fails to start ends with one
line naming the device and exit status 3, after every started device is closed.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import signal
import sys

from executive.config import ConfigError
from hal.errors import HalError

EXIT_CONFIG = 2
EXIT_DEVICE = 3

# One module per sub-command (see executive/commands/__init__.py); add new ones here.
COMMANDS = [
    "executive.commands.run",
    "executive.commands.control",
    "executive.commands.trace",
    "executive.commands.hal",
    "executive.commands.sim",
    "executive.commands.eval",
    "executive.commands.train",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pickfirst", description="A behaviour-tree executive for pick-and-place cells.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(name).register(sub)
    return parser


def _interrupt_on_sigterm() -> None:
    """SIGTERM (a supervisor, a timeout) ends a run like Ctrl-C: the cell is closed, the summary written."""
    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")
    try:
        signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        pass


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    _interrupt_on_sigterm()
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"pickfirst: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except HalError as exc:  # a device failed to start or failed outside any behaviour
        where = getattr(exc, "run_dir", None)
        print(f"pickfirst: device error: {exc}" + (f" (what was done is in {where})" if where else ""),
              file=sys.stderr)
        return EXIT_DEVICE
    except KeyboardInterrupt:
        print("pickfirst: interrupted; the run directory holds what was done", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
