"""`pickfirst train recognition`: the cross-domain matching networks (docs/recognition-nets.md);
`pickfirst train affordances`: the suction and grasp FCNs (perception/affordance_training.py).

    pickfirst train recognition --data DIR --out MODEL [--method two-stage] [--steps N]
        [--teacher-steps N] [--depth 18|34|50] [--width W] [--image-size PX] [--batch B]
        [--product-weights FILE | --teacher MODEL] [--device cpu|cuda] [--seed N]
        [--checkpoints DIR] [--resume] [--quiet]

Trains on DIR/train (known ARC items and the generated pool; DIR/test is never read),
writes MODEL (a few MB at the default width), and checkpoints to MODEL.ckpt/ (or
--checkpoints) as it goes; `--resume` continues an interrupted run from them. Several
processes: `torchrun --nproc_per_node N -m executive.cli train recognition ...`
(gloo on CPU, nccl on CUDA). A bad data set or setting is one line and exit status 2.

    pickfirst train affordances --kind suction|grasp --data DIR --out MODEL [--steps N] [--batch B]
        [--depth 18|34|50|101] [--width W] [--scale 1|0.5] [--labels both|trials|seal]
        [--lr LR] [--device cpu|cuda] [--seed N] [--checkpoints DIR] [--resume] [--quiet]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from executive.commands.arg_types import output_file

from perception.errors import PerceptionInputError

EXIT_DATA = 2


def register(subparsers: argparse._SubParsersAction) -> None:
    from perception.recognition_training import METHODS, TrainConfig

    d = TrainConfig()
    tr = subparsers.add_parser("train", help="train perception's networks")
    sub = tr.add_subparsers(dest="train_command", required=True)
    rec = sub.add_parser("recognition", help="cross-domain recognition networks (Table 3 rows)")
    rec.add_argument("--data", type=Path, required=True, help="recognition data set (pickfirst sim datagen --kind recognition)")
    rec.add_argument("--out", type=output_file, required=True, help="model file to write")
    rec.add_argument("--method", choices=METHODS, default=d.method, help=f"which Table 3 row (default {d.method})")
    rec.add_argument("--steps", type=int, default=d.steps, help=f"steps per trained observed stream (default {d.steps})")
    rec.add_argument("--teacher-steps", type=int, default=d.teacher_steps,
                     help=f"steps of the product-stream teacher (default {d.teacher_steps})")
    rec.add_argument("--depth", type=int, choices=(18, 34, 50), default=d.depth, help="ResNet depth (default 18)")
    rec.add_argument("--width", type=int, default=d.width, help=f"ResNet base width (default {d.width}; 64 = torchvision's)")
    rec.add_argument("--image-size", type=int, default=d.image_size, help=f"crop size in pixels (default {d.image_size})")
    rec.add_argument("--batch", type=int, default=d.batch, help=f"anchors per step and process (default {d.batch})")
    rec.add_argument("--lr", type=float, default=d.lr, help=f"learning rate (default {d.lr})")
    rec.add_argument("--known-fraction", type=float, default=d.known_fraction,
                     help=f"K-net: share of each batch from the known ARC items (default {d.known_fraction})")
    rec.add_argument("--product-weights", help="torchvision ResNet state_dict file (ImageNet) for the product stream")
    rec.add_argument("--teacher", help="a model file whose product stream to use as the teacher (skips training one)")
    rec.add_argument("--device", default=d.device, help="cpu, cuda or cuda:N (default cpu)")
    rec.add_argument("--seed", type=int, default=d.seed, help=f"seed (default {d.seed})")
    rec.add_argument("--checkpoints", type=Path, help="checkpoint folder (default MODEL.ckpt)")
    rec.add_argument("--resume", action="store_true", help="continue from the checkpoints")
    rec.add_argument("--quiet", action="store_true", help="no progress")
    rec.set_defaults(func=cmd_recognition)
    _register_affordances(sub)


def _register_affordances(sub) -> None:
    from perception.affordance_training import LABELS, AffordanceTrainConfig

    d = AffordanceTrainConfig()
    af = sub.add_parser("affordances", help="the suction or grasp FCN on an affordance data set (pickfirst sim datagen)")
    af.add_argument("--kind", choices=("suction", "grasp"), default="suction", help="which network (default suction)")
    af.add_argument("--data", type=Path, required=True, help="affordance data set (its train split is read)")
    af.add_argument("--out", type=output_file, required=True, help="model file to write")
    af.add_argument("--steps", type=int, default=d.steps, help=f"optimiser steps (default {d.steps})")
    af.add_argument("--batch", type=int, default=d.batch, help=f"views per step and process (default {d.batch})")
    af.add_argument("--depth", type=int, choices=(18, 34, 50, 101), default=d.depth, help="ResNet depth (default 18)")
    af.add_argument("--width", type=int, default=d.width, help=f"ResNet base width (default {d.width}; 64 = torchvision's)")
    af.add_argument("--output-stride", type=int, choices=(32, 16, 8), default=d.output_stride,
                    help=f"the trunks' output stride (default {d.output_stride}: dilated; 32 = the paper's)")
    af.add_argument("--scale", type=float, default=d.scale, help=f"towers' resolution (default {d.scale}: half)")
    af.add_argument("--labels", choices=LABELS, default=d.labels,
                    help="both: seal-model labels with the attempts over them (default); trials; seal")
    af.add_argument("--lr", type=float, default=d.lr, help=f"learning rate (default {d.lr})")
    af.add_argument("--device", default=d.device, help="cpu, cuda or cuda:N (default cpu)")
    af.add_argument("--seed", type=int, default=d.seed, help=f"seed (default {d.seed})")
    af.add_argument("--checkpoints", type=Path, help="checkpoint folder (default MODEL.ckpt)")
    af.add_argument("--resume", action="store_true", help="continue from the checkpoints")
    af.add_argument("--quiet", action="store_true", help="no progress")
    af.set_defaults(func=cmd_affordances)


def cmd_affordances(args: argparse.Namespace) -> int:
    from perception.affordance_training import AffordanceTrainConfig, AffordanceTrainer

    try:
        config = AffordanceTrainConfig(kind=args.kind, depth=args.depth, width=args.width, scale=args.scale,
                                       output_stride=args.output_stride,
                                       steps=args.steps, batch=args.batch, lr=args.lr, labels=args.labels,
                                       seed=args.seed, device=args.device)
        AffordanceTrainer(args.data, config, args.out, args.checkpoints, resume=args.resume, quiet=args.quiet,
                          say=lambda line: print(line, file=sys.stderr, flush=True)).run()
    except (FileNotFoundError, KeyError, ValueError, PerceptionInputError) as exc:
        print(f"pickfirst: train affordances: {exc}", file=sys.stderr)
        return EXIT_DATA
    return 0


def cmd_recognition(args: argparse.Namespace) -> int:
    from perception.recognition_training import TrainConfig, Trainer

    try:
        config = TrainConfig(method=args.method, depth=args.depth, width=args.width, image_size=args.image_size,
                             batch=args.batch, teacher_steps=args.teacher_steps, steps=args.steps, lr=args.lr,
                             known_fraction=args.known_fraction,
                             seed=args.seed, device=args.device, product_weights=args.product_weights,
                             teacher=args.teacher)
        trainer = Trainer(args.data, config, args.out, args.checkpoints, resume=args.resume, quiet=args.quiet,
                          say=lambda line: print(line, file=sys.stderr, flush=True))
        trainer.run()
    except (FileNotFoundError, KeyError, ValueError, PerceptionInputError) as exc:
        print(f"pickfirst: train recognition: {exc}", file=sys.stderr)
        return EXIT_DATA
    return 0
