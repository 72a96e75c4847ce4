"""pybullet, imported without its "pybullet build time" banner on standard output.

The banner is printed by the C extension at import; a command whose standard output is
JSON (the `pickfirst run` summary) must not carry it. Import pybullet from here.
"""
from __future__ import annotations

import os
import sys


def _import_quietly():
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):  # no real stdout (embedded, captured): import as is
        import pybullet
        return pybullet
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            import pybullet
    finally:
        os.dup2(saved, 1)
        os.close(saved)
    return pybullet


p = _import_quietly()
