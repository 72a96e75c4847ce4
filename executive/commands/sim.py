"""`pickfirst sim datagen`: make a labelled affordance data set in the pybullet cell;
`pickfirst sim prepare-items`: preprocess the ARC item meshes into the cache (docs/arc-items.md).

    pickfirst sim prepare-items [--items DIR] [--quiet]

    pickfirst sim datagen --out DIR [--scenes N] [--seed S] [--workers K] [--ray ADDRESS] [--split train|test|both]
                          [--objects N] [--suction-trials N] [--grasp-trials N] [--grasp-candidate-trials N] [--label-radius PX] [--seal-stride PX]
                          [--porous-fraction F] [--depth-noise M] [--overwrite] [--quiet]

The scenes, views and labels are made by `sim.datagen` (docs/datagen.md); this command
adds each scene's fused heightmap (perception.dataset.write_heightmap) as the scene is
written, since `sim` does not import perception, and shows progress on stderr: one
line per scene, a total at the end.

This is the one executive module that imports `sim` (the dependency rule's declared
exception, docs/architecture.md): running a task never touches the simulator but
through the HAL; this tool of the sim cell drives it directly.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from executive.commands.arg_types import fraction, non_negative_float, non_negative_int, output_dir, positive_int
from perception.dataset import write_heightmap

EXIT_USAGE = 2


def _datagen():
    import sim.datagen  # here, not at the top: `pickfirst run` should not load the sim data tools

    return sim.datagen






def register(subparsers: argparse._SubParsersAction) -> None:
    sim = subparsers.add_parser("sim", help="tools of the pybullet cell")
    sub = sim.add_subparsers(dest="sim_command", required=True)
    dg = sub.add_parser("datagen", help="make a labelled suction / grasp data set (docs/datagen.md), "
                                        "or a recognition data set (--kind recognition, docs/recognition-data.md)")
    dg.add_argument("--out", type=output_dir, required=True, help="data-set folder (one sub-folder per split)")
    dg.add_argument("--kind", choices=("affordances", "recognition"), default="affordances",
                    help="affordances (default): suction and grasp labels; recognition: held items and the catalog")
    dg.add_argument("--samples-per-item", type=positive_int, default=4,
                    help="recognition: presentations per item (default 4)")
    dg.add_argument("--known-samples-per-item", type=positive_int,
                    help="recognition, train split: presentations per known ARC item (default: --samples-per-item)")
    dg.add_argument("--pool-items", type=non_negative_int, default=200,
                    help="recognition: generated products in the train split (default 200)")
    dg.add_argument("--scenes", type=non_negative_int, default=10, help="scenes per split (default 10)")
    dg.add_argument("--seed", type=non_negative_int, default=0, help="base seed (default 0)")
    dg.add_argument("--workers", type=positive_int, default=1, help="worker processes (default 1)")
    dg.add_argument("--ray", metavar="ADDRESS",
                    help="affordances: each scene a Ray task (pip install 'pickfirst[ray]'): 'local' starts Ray here "
                         "with --workers CPUs; 'auto' or 'ray://HEAD:10001' joins a cluster (out must be on storage "
                         "every node mounts)")
    dg.add_argument("--split", choices=("train", "test", "both"), default="both",
                    help="train (known objects), test (novel objects) or both (default)")
    dg.add_argument("--objects", type=non_negative_int, default=10, help="objects per scene (default 10)")
    dg.add_argument("--suction-trials", type=non_negative_int, default=100,
                    help="suction attempts per view (default 100)")
    dg.add_argument("--grasp-trials", type=non_negative_int, default=40,
                    help="parallel-jaw attempts per scene, cells drawn uniformly over the objects (default 40)")
    dg.add_argument("--grasp-candidate-trials", type=non_negative_int, default=0,
                    help="more parallel-jaw attempts per scene, drawn where the fingers have room beside an "
                         "object (default 0)")
    dg.add_argument("--label-radius", type=non_negative_int, default=2,
                    help="pixels around a suction attempt that take its verdict (default 2; 0 = its pixel only)")
    dg.add_argument("--seal-stride", type=non_negative_int, default=4,
                    help="dense seal-model suction labels every PX pixels, in label-seal/ (default 4; 0 = none)")
    dg.add_argument("--porous-fraction", type=fraction, default=0.1, help="porous objects (default 0.1)")
    dg.add_argument("--object-set", choices=("blobs", "arc"), default="blobs",
                    help="affordances: random_urdfs blobs (default) or the ARC items (test: novel items only; "
                         "train: known items and known-pool blobs)")
    dg.add_argument("--camera-noise", action="store_true",
                    help="affordances: the cameras' SR300-like sensor model (depth holes, noise), as the cell's")
    dg.add_argument("--depth-noise", type=non_negative_float, default=0.0,
                    help="std dev of rendered depth, metres (default 0)")
    dg.add_argument("--overwrite", action="store_true", help="replace the split folders if they hold files")
    dg.add_argument("--quiet", action="store_true", help="no progress lines, only the total")
    dg.set_defaults(func=cmd_datagen)
    pi = sub.add_parser("prepare-items", help="preprocess the ARC items' meshes into the cache (docs/arc-items.md)")
    pi.add_argument("--items", type=Path, default=None,
                    help="item folder (default: $PICKFIRST_ARC_DATA/items, else ../shared/data/arc2017/items)")
    pi.add_argument("--quiet", action="store_true", help="no progress lines, only the total")
    pi.set_defaults(func=cmd_prepare_items)


def cmd_prepare_items(args: argparse.Namespace) -> int:
    """Build every item's cached assets; exit 1 if an item could not be prepared or was left out."""
    from sim.arc_items import ItemError, read_items
    from sim.item_assets import cache_root, prepare_all

    try:
        items = read_items(args.items)
    except ItemError as exc:
        print(f"pickfirst: sim prepare-items: {exc}", file=sys.stderr)
        return EXIT_USAGE
    t0 = time.perf_counter()

    def progress(i: int, n: int, name: str) -> None:
        if not args.quiet:
            print(f"prepare-items [{i + 1}/{n}] {name}", file=sys.stderr, flush=True)

    results = prepare_all(list(items), progress)
    failed = [(item.name, r) for item, r in results if isinstance(r, Exception)]
    for name, exc in failed:
        print(f"pickfirst: sim prepare-items: {exc}", file=sys.stderr)
    for name, why in items.problems.items():
        print(f"pickfirst: sim prepare-items: {why} (left out)", file=sys.stderr)
    print(f"prepare-items: {len(results) - len(failed)} of {len(results) + len(items.problems)} items ready in "
          f"{cache_root() / 'arc-items'} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 1 if failed or items.problems else 0


def cmd_datagen(args: argparse.Namespace) -> int:
    if args.kind == "recognition":
        if args.ray:
            print("pickfirst: sim datagen: --ray makes affordance scenes; recognition data sets use one process",
                  file=sys.stderr)
            return EXIT_USAGE
        return _recognition_datagen(args)
    datagen = _datagen()
    from sim.datagen.ray_engine import RayUnavailable
    try:
        config = datagen.DatagenConfig(objects=args.objects, suction_trials=args.suction_trials,
                                       grasp_trials=args.grasp_trials,
                                       grasp_candidate_trials=args.grasp_candidate_trials,
                                       label_radius_px=args.label_radius,
                                       seal_label_stride=args.seal_stride, porous_fraction=args.porous_fraction,
                                       depth_noise=args.depth_noise, object_set=args.object_set,
                                       camera_noise=args.camera_noise)
    except ValueError as exc:
        print(f"pickfirst: sim datagen: {exc}", file=sys.stderr)
        return EXIT_USAGE
    splits = ["train", "test"] if args.split == "both" else [args.split]
    total = args.scenes * len(splits)
    done = 0
    t0 = time.perf_counter()

    def on_scene(s) -> None:
        nonlocal done
        write_heightmap(Path(s.split_dir), s.scene)
        done += 1
        if not args.quiet:
            print(f"datagen {s.split}/{s.scene}: {s.objects} objects, suction {s.suction_good}/{s.suction_trials} "
                  f"good, grasp {s.grasp_good}/{s.grasp_trials} good, {s.seconds:.1f} s [{done}/{total}]",
                  file=sys.stderr, flush=True)

    try:
        summaries = datagen.generate(args.out, splits, args.scenes, args.seed, config, workers=args.workers,
                                     on_scene=on_scene, overwrite=args.overwrite, ray_address=args.ray)
    except (FileExistsError, RayUnavailable) as exc:
        print(f"pickfirst: sim datagen: {exc}", file=sys.stderr)
        return EXIT_USAGE
    wall = time.perf_counter() - t0
    for split in splits:
        mine = [s for s in summaries if s.split == split]
        st, sg = sum(s.suction_trials for s in mine), sum(s.suction_good for s in mine)
        gt, gg = sum(s.grasp_trials for s in mine), sum(s.grasp_good for s in mine)
        print(f"datagen {split}: {len(mine)} scenes, {st} suction attempts ({sg} good), {gt} grasp attempts "
              f"({gg} good) -> {Path(args.out) / split}", file=sys.stderr)
    engine = f"Ray at {args.ray}" if args.ray else f"{args.workers} worker(s)"
    print(f"datagen: {len(summaries)} scenes in {wall:.1f} s with {engine}", file=sys.stderr)
    return 0


def _recognition_datagen(args: argparse.Namespace) -> int:
    from sim.arc_items import ItemError
    from sim.datagen.recognition import RecognitionConfig, generate

    splits = ["train", "test"] if args.split == "both" else [args.split]
    t0 = time.perf_counter()
    say = (lambda line: None) if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    try:
        config = RecognitionConfig(samples_per_item=args.samples_per_item, pool_items=args.pool_items, seed=args.seed,
                                   known_samples_per_item=args.known_samples_per_item)
        meta = generate(args.out, splits, config, overwrite=args.overwrite, progress=say)
    except (ValueError, FileExistsError, ItemError) as exc:
        print(f"pickfirst: sim datagen: {exc}", file=sys.stderr)
        return EXIT_USAGE
    counts = ", ".join(f"{s} {meta['splits'][s]} samples" for s in splits)
    print(f"datagen recognition: {counts} -> {args.out} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0
