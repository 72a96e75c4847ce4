"""`pickfirst run`: run the stow or the pick task on a deployment."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from executive.commands.arg_types import non_negative_int, output_dir, output_file, positive_float, positive_int
from executive.config import DEFAULT_DEPLOYMENT, load_deployment




def register(subparsers: argparse._SubParsersAction) -> None:
    run = subparsers.add_parser("run", help="run the stow or pick task on a deployment")
    run.add_argument("--deployment", type=Path, default=DEFAULT_DEPLOYMENT,
                     help="deployment TOML file (default: deployments/sim.toml)")
    run.add_argument("--seed", type=non_negative_int, help="scene seed (sim backends), overrides [sim].seed")
    run.add_argument("--objects", type=positive_int,
                     help="objects in the source (sim backends), overrides [sim].objects")
    run.add_argument("--budget", type=positive_float, help="time budget in seconds of the run clock")
    run.add_argument("--task", choices=("stow", "pick"), default="stow",
                     help="stow: everything from the source into storage; pick: the ordered items into boxes")
    run.add_argument("--task-file", type=Path, metavar="PATH",
                     help="pick: ARC task files, a directory with item_location_file.json and order_file.json "
                          "(or one combined JSON file); in sim, default: an order drawn from the bins")
    run.add_argument("--order-items", type=positive_int, default=5,
                     help="pick in sim without --task-file: items in the drawn order (default 5)")
    run.add_argument("--runs-dir", type=output_dir, default=Path("runs"), help="where run directories go (default: runs)")
    run.add_argument("--quiet", action="store_true", help="no progress lines, only the summary")
    run.add_argument("--html", nargs="?", const=True, default=None, type=output_file, metavar="FILE",
                     help="also write the trace viewer (default FILE: <run dir>/trace.html)")
    run.set_defaults(func=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    deployment = load_deployment(args.deployment)
    from executive.runner import RunOptions, run_task  # heavy imports only once the file is valid

    if args.task_file is not None and args.task != "pick":
        raise SystemExit("pickfirst: --task-file is for --task pick")
    options = RunOptions(seed=args.seed, objects=args.objects, budget_s=args.budget, runs_dir=args.runs_dir,
                         html=args.html, task=args.task, task_file=args.task_file, order_items=args.order_items)
    say = (lambda line: None) if args.quiet else None
    summary = run_task(deployment, options, say)
    keys = ("status", "objects_total", "objects_stowed", "recognition_correct", "attempts", "successes",
            "success_rate", "wall_s", "sim_s", "run_dir") + (("order",) if args.task == "pick" else ()) \
        + (("html",) if args.html else ())
    print(json.dumps({k: summary.get(k) for k in keys}, indent=2))
    return 0
