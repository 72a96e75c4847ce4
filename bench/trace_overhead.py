"""What the trace recorder costs per tick: a 200-node tree ticked bare and recorded.

    .venv/bin/python -m bench.trace_overhead [--ticks 3000] [--rounds 6] [--writes 0] [--json]

Two identical trees of trivial behaviours (20 composites, sequences and selectors
alternating under a root sequence, and 179 leaves; every node is ticked every tick,
and one leaf in seven returns FAILURE under a selector so statuses vary) are ticked in
alternating rounds, one bare, one with `executive.trace.TraceRecorder` writing to a
temporary file (visitor, post-tick handler, a JSON line flushed per tick; artifacts
off). The report gives the median and 90th percentile per-tick time of each and the
ratio of the medians; the target is <= 1.2 (format /2 writes only what changed). `--writes K` makes K leaves write a
blackboard key every tick (recorded as blackboard writes with value summaries).
"""
from __future__ import annotations

import argparse
import gc
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import py_trees
from py_trees.blackboard import Blackboard
from py_trees.common import Access, Status

from executive.trace import TraceRecorder

NODES = 200
TARGET = 1.2


class Leaf(py_trees.behaviour.Behaviour):
    def __init__(self, name: str, result: Status, key: str | None = None) -> None:
        super().__init__(name)
        self.result = result
        self.key = key
        self.count = 0
        if key is not None:
            self.bb = self.attach_blackboard_client(name=name, namespace="/bench")
            self.bb.register_key(key=key, access=Access.WRITE)

    def update(self) -> Status:
        self.count += 1
        if self.key is not None:
            setattr(self.bb, self.key, self.count)
        return self.result


def build_tree(writes: int = 0, nodes: int = NODES, tag: str = "") -> py_trees.behaviour.Behaviour:
    """A tree of exactly `nodes` nodes, every one ticked on every tick."""
    root = py_trees.composites.Sequence(f"root{tag}", memory=False)
    composites = 20
    leaves = nodes - 1 - composites
    per = [leaves // composites + (1 if k < leaves % composites else 0) for k in range(composites)]
    n = 0
    for k, count in enumerate(per):
        selector = k % 2 == 1
        parent = (py_trees.composites.Selector if selector else py_trees.composites.Sequence)(
            f"{'sel' if selector else 'seq'}{k}{tag}", memory=False)
        for j in range(count):
            # a selector ticks its children until one succeeds: fail all but the last
            result = Status.FAILURE if selector and j < count - 1 else Status.SUCCESS
            key = f"k{n}" if n < writes else None
            parent.add_child(Leaf(f"leaf{n}{tag}", result, key))
            n += 1
        root.add_child(parent)
    assert sum(1 for _ in root.iterate()) == nodes
    return root


def _round(tree: py_trees.trees.BehaviourTree, ticks: int) -> list[float]:
    out = []
    now = time.perf_counter
    for _ in range(ticks):
        t0 = now()
        tree.tick()
        out.append(now() - t0)
    return out


def measure(ticks: int = 3000, rounds: int = 6, writes: int = 0) -> dict:
    bare = py_trees.trees.BehaviourTree(build_tree(writes, tag="-bare"))
    traced = py_trees.trees.BehaviourTree(build_tree(writes, tag="-traced"))
    with tempfile.TemporaryDirectory() as tmp:
        recorder = TraceRecorder(Path(tmp) / "trace.jsonl", traced, {"run_id": "bench"}, artifacts=None)
        stream = Blackboard.activity_stream
        per = max(ticks // rounds, 1)
        times = {"bare": [], "recorded": []}
        try:
            for _ in range(10):  # warm up both
                bare.tick()
                traced.tick()
            for k in range(rounds):
                for name in (("bare", "recorded") if k % 2 == 0 else ("recorded", "bare")):
                    gc.collect()
                    # the bare tree must not pay for the recorder's blackboard activity stream
                    Blackboard.activity_stream = stream if name == "recorded" else None
                    times[name] += _round(traced if name == "recorded" else bare, per)
        finally:
            Blackboard.activity_stream = stream
            recorder.close("bench")
        size = (Path(tmp) / "trace.jsonl").stat().st_size
    result = {"nodes": NODES, "ticks_each": len(times["bare"]), "rounds": rounds, "blackboard_writes_per_tick": writes,
              "trace_bytes_per_tick": round(size / max(recorder.ticks, 1)),
              "python": platform.python_version(), "py_trees": py_trees.version.__version__, "machine": platform.machine()}
    for name, values in times.items():
        values.sort()
        result[f"{name}_median_ms"] = round(statistics.median(values) * 1e3, 4)
        result[f"{name}_p90_ms"] = round(values[int(0.9 * (len(values) - 1))] * 1e3, 4)
    result["ratio"] = round(result["recorded_median_ms"] / result["bare_median_ms"], 3)
    result["target"] = TARGET
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=3000, help="ticks per tree in all (default 3000)")
    parser.add_argument("--rounds", type=int, default=6, help="alternating rounds (default 6)")
    parser.add_argument("--writes", type=int, default=0, help="leaves writing a blackboard key per tick (default 0)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args(argv)
    r = measure(args.ticks, args.rounds, args.writes)
    if args.json:
        print(json.dumps(r, indent=2))
    else:
        print(f"trace recorder overhead, {r['nodes']}-node tree, {r['ticks_each']} ticks each, "
              f"{r['blackboard_writes_per_tick']} blackboard writes per tick (Python {r['python']}, "
              f"py_trees {r['py_trees']})")
        print(f"  bare      median {r['bare_median_ms']:.3f} ms/tick  p90 {r['bare_p90_ms']:.3f} ms")
        print(f"  recorded  median {r['recorded_median_ms']:.3f} ms/tick  p90 {r['recorded_p90_ms']:.3f} ms"
              f"  ({r['trace_bytes_per_tick']} bytes/tick)")
        verdict = "within" if r["ratio"] <= TARGET else "OVER"
        print(f"  ratio {r['ratio']:.2f}x ({verdict} the {TARGET}x target)")
    return 0 if r["ratio"] <= TARGET else 1


if __name__ == "__main__":
    sys.exit(main())
