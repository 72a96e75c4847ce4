"""`pickfirst eval affordances`: the geometric baselines against a labelled data set;
`pickfirst eval recognition`: the recognizers against a recognition data set (Table 3).

    pickfirst eval affordances --data DIR [--split test] [--suction-model M] [--grasp-model G]
        [--physical [--top K] [--scenes N]] [--out DIR] [--quiet]
    pickfirst eval recognition --data DIR [--split test] [--weight-sigma G] [--model FILE ...] [--out DIR]

Scores the suction and grasp baselines of `perception` on every scene of DIR/<split>
(perception.evaluation), prints the paper's Table 2 layout as Markdown (precision of
the top-1, 1 %, 5 %, 10 % predictions; one row for the dense maps, one for the ranked
proposals) followed by how many selected predictions were labelled behind each value,
and with --out writes table.md, table.json (perception.metrics.table_json) and
counts.json there. Trained FCNs add their rows in the same run. `--physical` adds the
physical column: each method's top-1 and top-K picks tried in the rebuilt scenes
(executive.physical_trials), written to physical.json with --out. An incomplete data set is one line naming what is missing, exit
status 2.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from executive.commands.arg_types import output_dir

from perception.errors import PerceptionInputError
from perception.evaluation import counts_markdown, evaluate_split
from perception.metrics import table_json, table_markdown

EXIT_DATA = 2


def register(subparsers: argparse._SubParsersAction) -> None:
    ev = subparsers.add_parser("eval", help="evaluate perception against labelled data")
    sub = ev.add_subparsers(dest="eval_command", required=True)
    aff = sub.add_parser("affordances", help="suction and grasp baselines vs. a data set's labels (Table 2)")
    aff.add_argument("--data", type=Path, required=True, help="data-set folder (pickfirst sim datagen --out)")
    aff.add_argument("--split", default="test", help="split to evaluate (default test)")
    aff.add_argument("--out", type=output_dir, help="write table.md, table.json and counts.json here")
    aff.add_argument("--quiet", action="store_true", help="no progress lines")
    aff.add_argument("--suction-model", type=Path, help="a trained suction FCN (pickfirst train affordances): its row")
    aff.add_argument("--device", default="cpu", help="where a network runs: cpu, cuda (default cpu)")
    aff.add_argument("--suction-labels", choices=("trials", "seal"), default="trials",
                     help="score suction against the attempts (label/, default) or the seal model (label-seal/)")
    aff.add_argument("--grasp-model", type=Path, help="a trained grasp FCN (pickfirst train affordances): its row")
    aff.add_argument("--physical", action="store_true",
                     help="also try each method's top-1 and top-K picks in the rebuilt scenes (the physical column)")
    aff.add_argument("--top", type=int, default=5, help="physical: spaced picks tried per view / heightmap (default 5)")
    aff.add_argument("--scenes", type=int, help="physical: only the first N scenes of the split")
    aff.set_defaults(func=cmd_affordances)
    rec = sub.add_parser("recognition", help="recognizers vs. a recognition data set (Table 3 layout)")
    rec.add_argument("--data", type=Path, required=True, help="data-set folder (pickfirst sim datagen --kind recognition)")
    rec.add_argument("--split", default="test", help="split to evaluate (default test)")
    rec.add_argument("--weight-sigma", type=float, default=1.4,
                     help="grams of noise on the weighed item, as a scale delta (default 1.4)")
    rec.add_argument("--model", type=Path, action="append", default=[],
                     help="a trained model file (pickfirst train recognition); repeat for several; its rows follow the colour matcher's")
    rec.add_argument("--device", default="cpu", help="where the models run: cpu, cuda (default cpu)")
    rec.add_argument("--out", type=output_dir, help="write table.md and table.json here")
    rec.set_defaults(func=cmd_recognition)


def report_markdown(evaluation) -> str:
    """The table, then the labelled counts behind it and what the split holds."""
    ev = evaluation
    return (table_markdown(ev.results()) + "\nLabelled selections behind each value (TP / TP + FP):\n\n"
            + counts_markdown(ev)
            + f"\n{ev.split}: {ev.scenes} scenes, {ev.views} views; {ev.suction_trials} suction attempts "
              f"({ev.suction_pixels['good']} good / {ev.suction_pixels['bad']} bad labelled pixels), "
              f"{sum(ev.grasp_labels.values())} grasp attempts ({ev.grasp_labels['good']} good).\n")


def cmd_affordances(args: argparse.Namespace) -> int:
    say = (lambda line: None) if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    try:
        ev = evaluate_split(args.data, args.split, progress=say, suction_model=args.suction_model, device=args.device,
                            suction_labels=args.suction_labels, grasp_model=args.grasp_model)
        physical = _physical(args, say) if args.physical else None
    except (FileNotFoundError, PerceptionInputError, ValueError) as exc:
        print(f"pickfirst: eval affordances: {exc}", file=sys.stderr)
        return EXIT_DATA
    text = report_markdown(ev)
    if physical is not None:
        text += (f"\nPhysical trials ({physical.scenes} scenes, {physical.views} views; every method's picks "
                 f"tried in the rebuilt scenes):\n\n" + physical.markdown())
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "table.md").write_text(text, encoding="utf-8")
        (args.out / "table.json").write_text(table_json(ev.results()) + "\n", encoding="utf-8")
        (args.out / "counts.json").write_text(json.dumps(ev.as_dict(), indent=2) + "\n", encoding="utf-8")
        if physical is not None:
            (args.out / "physical.json").write_text(json.dumps(physical.as_dict(), indent=2) + "\n", encoding="utf-8")
    print(text, end="")
    say(f"eval: {ev.scenes} scenes, {ev.views} views in {ev.seconds:.1f} s")
    return 0


def _physical(args: argparse.Namespace, say):
    from executive.physical_trials import physical_trials  # pybullet only when asked for

    nets = {}
    if args.suction_model is not None or args.grasp_model is not None:
        from perception.affordance_model import GraspNet, SuctionNet

        if args.suction_model is not None:
            nets["suction_net"] = SuctionNet.load(args.suction_model, args.device)
        if args.grasp_model is not None:
            nets["grasp_net"] = GraspNet.load(args.grasp_model, args.device)
    if args.scenes is not None and args.scenes < 1:
        raise ValueError(f"--scenes must be >= 1, got {args.scenes}")
    return physical_trials(args.data, args.split, k=args.top, progress=say, scenes=args.scenes, **nets)


def cmd_recognition(args: argparse.Namespace) -> int:
    from perception.recognition_eval import markdown, table3

    try:
        table = table3(args.data, args.split, weight_sigma_g=args.weight_sigma, models=args.model, device=args.device)
    except (FileNotFoundError, KeyError, PerceptionInputError) as exc:
        print(f"pickfirst: eval recognition: {exc}", file=sys.stderr)
        return EXIT_DATA
    text = markdown(table) + "\n"
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "table.md").write_text(text, encoding="utf-8")
        (args.out / "table.json").write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    print(text, end="")
    return 0
