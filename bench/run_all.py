"""Run every benchmark (`make bench`), each in its own process, and say which met its target.

Each benchmark measures its subject against a baseline in the same run and exits 1 when
it misses its target; this runs them one after another (they compete for the CPU if run
side by side) and exits 1 if any missed.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHMARKS = [
    [sys.executable, str(HERE / "bench_heightmap.py")],
    [sys.executable, str(HERE / "bench_suction.py")],
    [sys.executable, str(HERE / "bench_grasp.py")],
    [sys.executable, str(HERE / "bench_recognition.py")],
    [sys.executable, str(HERE / "bench_affordance_fcn.py")],
    [sys.executable, "-m", "bench.trace_overhead"],
]


def main() -> int:
    results = []
    for cmd in BENCHMARKS:
        name = cmd[-1].rsplit("/", 1)[-1]
        print(f"== {name}", flush=True)
        rc = subprocess.call(cmd, cwd=HERE.parent)
        results.append((name, rc))
    print("\n".join(f"{'ok  ' if rc == 0 else 'MISS'} {name}" for name, rc in results))
    return 0 if all(rc == 0 for _, rc in results) else 1


if __name__ == "__main__":
    sys.exit(main())
