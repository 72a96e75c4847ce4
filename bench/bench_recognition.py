"""Benchmark: one recognition (all four station cameras, the 40-item ARC catalog), learned vs colour.

    python bench/bench_recognition.py [--data DIR] [--model FILE] [--device cpu|cuda] [--runs N]

Times, on the same held objects in the same run, what the tree's `Recognize` spends per
presentation: the colour matcher (`ProductIndex.view_distances`: segmentation, descriptor,
distances to 40 x 6 product images) and the learned recognizer
(`LearnedRecognizer.view_distances`: segmentation, crops, the observed streams of K-net and
N-net on all views in one batch, distances to the cached product features; for a model
that fuses the colour matcher, its distances too). Prints the machine, median [p10, p90]
milliseconds of each and their ratio. Data: the test split of
a recognition data set (`make recognition-data`); with none at DIR, one sample per item
is generated into a temporary folder first (about a minute). No target: exit status 0.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run as a script from anywhere

import torch  # noqa: E402

from perception.benchmark import compare, machine_description, report  # noqa: E402
from perception.recognition import ProductIndex  # noqa: E402
from perception.recognition_eval import iter_samples, load_catalog  # noqa: E402
from perception.recognition_model import LearnedRecognizer  # noqa: E402

DEFAULT_MODEL = ROOT / "perception" / "models" / "recognition-two-stage.pt"


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT / "runs" / "recognition-data")
    ap.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--samples", type=int, default=8, help="held objects cycled through")
    args = ap.parse_args(argv)
    data = args.data
    if not (data / "test" / "samples.json").is_file():
        from sim.datagen.recognition import RecognitionConfig, generate
        data = Path(tempfile.mkdtemp(prefix="bench-recognition-"))
        print(f"no recognition data at {args.data}; generating one sample per item into {data}", file=sys.stderr)
        generate(data, ["test"], RecognitionConfig(samples_per_item=1, pool_items=0))
    catalog = [c for c in load_catalog(data) if c.source == "arc"]
    items = [(c.name, c.images) for c in catalog]
    samples = []
    for s in iter_samples(data, "test"):
        samples.append(s)
        if len(samples) == args.samples:
            break
    colour = ProductIndex(items)
    learned = LearnedRecognizer.load(args.model, args.device)
    learned.index(items)
    state = {"k": 0}

    def one(recognizer):
        def run():
            s = samples[state["k"] % len(samples)]
            state["k"] += 1
            recognizer.view_distances(s.views, s.tcp, {})
            if args.device.startswith("cuda"):
                torch.cuda.synchronize()
        return run

    print(machine_description() + f"; torch {torch.__version__} ({torch.get_num_threads()} threads), device {args.device}")
    print(f"one recognition: {len(samples[0].views)} views of 640 x 480, {len(items)} catalog items, {args.runs} runs; "
          "milliseconds: median [p10, p90]; xN = colour / learned")
    result = compare(one(learned), one(colour), args.runs)
    print(report(f"learned {learned.method} (vs colour matcher)", result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
