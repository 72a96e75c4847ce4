"""`pickfirst`: the command line.

    pickfirst run [--deployment FILE] [--seed N] [--objects N] [--budget SECONDS]

A bad deployment ends with one line naming the file, the key and what was expected,
and exit status 2; nothing is started. A device that fails to start ends with one
line naming the device and exit status 3, after every started device is closed.
"""
from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
from pathlib import Path

from executive.config import DEFAULT_DEPLOYMENT, ConfigError, load_deployment
from hal.errors import HalError

EXIT_CONFIG = 2
EXIT_DEVICE = 3


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text}")
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pickfirst", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run the stow task on a deployment")
    run.add_argument("--deployment", type=Path, default=DEFAULT_DEPLOYMENT,
                     help="deployment TOML file (default: deployments/sim.toml)")
    run.add_argument("--seed", type=_positive_int, help="scene seed (sim backends), overrides [sim].seed")
    run.add_argument("--objects", type=_positive_int, help="objects in the source (sim), overrides [sim].objects")
    run.add_argument("--budget", type=_positive_float, help="time budget in seconds of the run clock")
    run.add_argument("--runs-dir", type=Path, default=Path("runs"), help="where run directories go (default: runs)")
    run.add_argument("--quiet", action="store_true", help="no progress lines, only the summary")
    run.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return parser


def cmd_run(args: argparse.Namespace) -> int:
    deployment = load_deployment(args.deployment)
    from executive.runner import RunOptions, run_stow  # heavy imports only once the file is valid

    options = RunOptions(seed=args.seed, objects=args.objects, budget_s=args.budget, runs_dir=args.runs_dir)
    say = (lambda line: None) if args.quiet else None
    summary = run_stow(deployment, options, say)
    keys = ("status", "objects_total", "objects_stowed", "recognition_correct", "attempts", "successes",
            "success_rate", "wall_s", "sim_s", "run_dir")
    print(json.dumps({k: summary.get(k) for k in keys}, indent=2))
    return 0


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
    _interrupt_on_sigterm()
    logging.basicConfig(level=logging.DEBUG if getattr(args, "verbose", False) else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        if args.command == "run":
            return cmd_run(args)
    except ConfigError as exc:
        print(f"pickfirst: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except HalError as exc:  # a device failed to start or failed outside any behaviour
        print(f"pickfirst: device error: {exc} (the run directory holds what was done)", file=sys.stderr)
        return EXIT_DEVICE
    except KeyboardInterrupt:
        print("pickfirst: interrupted; the run directory holds what was done", file=sys.stderr)
        return 130
    return 1


if __name__ == "__main__":
    sys.exit(main())
