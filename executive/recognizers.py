"""The recognizer a run uses, built from the deployment's `[perception]` settings and the catalog.

`recognizer = "colour"`: `perception.recognition.ProductIndex` (training-free); any
other value: a trained model file (`perception.recognition_model.LearnedRecognizer`),
its product features cached by the model and the catalog's content hash in
`$PICKFIRST_CACHE/recognition-features` (else `~/.cache/pickfirst/...`). Either way a
product image that cannot be used leaves its item out of recognition with a warning
(the item can still be identified by weight); the run goes on.
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from perception.errors import PerceptionInputError
from perception.recognition import ProductIndex
from perception.recognition_model import LearnedRecognizer


def feature_cache() -> Path:
    env = os.environ.get("PICKFIRST_CACHE")
    if env:
        return Path(env) / "recognition-features"
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "pickfirst" / "recognition-features"


def build_recognizer(settings: Any, items: Sequence[tuple[str, Sequence[np.ndarray]]], device: str = "cpu") -> Any:
    """`settings`: the deployment's PerceptionConfig (`recognizer`, `recognition_model`)."""
    if settings.recognizer == "colour":
        return colour_index(items)
    model = LearnedRecognizer.load(settings.recognition_model, device)
    if model.method != settings.recognizer:
        raise PerceptionInputError(f"{settings.recognition_model}: a {model.method!r} model, not the "
                                   f"{settings.recognizer!r} that [perception] recognizer asks for")
    model.index(items, feature_cache())
    return model


def colour_index(items: Sequence[tuple[str, Sequence[np.ndarray]]]) -> ProductIndex:
    """A ProductIndex of every usable product image; unusable ones are skipped with a warning."""
    return ProductIndex(items, skip_unusable=True)
