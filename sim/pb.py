"""pybullet, imported without its "pybullet build time" banner.

The C extension prints the banner on standard error at import, ahead of a run's own
progress lines; it tells a user nothing. Import pybullet from here. An import error
still surfaces: it is raised as an exception after the stream is restored.
"""
from __future__ import annotations

import os
import sys


def _import_quietly():
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no real stderr (embedded, captured): import as is
        import pybullet
        return pybullet
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 2)
            import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet


p = _import_quietly()


def run_to_end(routine):
    """Run a step routine (a generator yielding once per physics step) to its end; its return value."""
    while True:
        try:
            next(routine)
        except StopIteration as done:
            return done.value
