"""The blob world for tests of the tree's logic: random_urdfs shapes in flat colours, noise-free cameras.

The default deployment's scene is the ARC items through the sensor models (docs/arc-items.md,
docs/sensor-models.md); tests that check what the tree does with an easy, fully controlled
scene (every object stowed, the same seed the same run, faults recovered) run on a copy of a
deployment with `[sim] object_set = "blobs"` and `camera_noise = false`.
"""
from __future__ import annotations

import re
from pathlib import Path

BLOB_SETTINGS = {"object_set": '"blobs"', "camera_noise": "false"}


def blob_text(text: str) -> str:
    """A deployment's text with its [sim] section set to the blob world."""
    for key, value in BLOB_SETTINGS.items():
        line = re.compile(rf"^{key}\s*=.*$", re.M)
        if line.search(text):
            text = line.sub(f"{key} = {value}", text, count=1)
        else:
            text = re.sub(r"^\[sim\][^\n]*$", lambda m: f"{m.group(0)}\n{key} = {value}", text, count=1, flags=re.M)
    return text


def blob_deployment(source: Path, folder: Path, name: str | None = None, extra: str = "") -> Path:
    """Write the blob-world copy of deployment `source` into `folder`, with `extra` TOML
    (e.g. `[[faults]]` tables) appended; its path."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / (name or f"blob-{source.name}")
    path.write_text(blob_text(source.read_text()) + extra)
    return path
