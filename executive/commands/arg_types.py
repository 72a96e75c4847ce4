"""argparse `type=` checkers shared by the sub-commands: a bad number is a usage error
(exit 2, argparse's message), never a traceback."""
from __future__ import annotations

import argparse
import os
from pathlib import Path


def _checked(text: str, convert, ok, expected: str):
    try:
        value = convert(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text}") from None
    if not ok(value):
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text}")
    return value


def non_negative_int(text: str) -> int:
    return _checked(text, int, lambda v: v >= 0, "a non-negative integer")


def positive_int(text: str) -> int:
    return _checked(text, int, lambda v: v >= 1, "a positive integer")


def positive_float(text: str) -> float:
    return _checked(text, float, lambda v: v > 0, "a positive number")


def non_negative_float(text: str) -> float:
    return _checked(text, float, lambda v: v >= 0.0, "a non-negative number")


def fraction(text: str) -> float:
    return _checked(text, float, lambda v: 0.0 <= v <= 1.0, "a fraction in [0, 1]")


def _writable_from(path: Path) -> None:
    """The nearest existing folder above `path` is a folder this process may write in."""
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"{path}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{path}: {parent} is not writable")


def output_dir(text: str) -> Path:
    """A folder to write into: an existing folder, or one that can be made (checked before
    anything is written, so a bad path is one line and exit 2, never a half-written output)."""
    path = Path(text)
    if path.exists():
        if not path.is_dir():
            raise argparse.ArgumentTypeError(f"{path} exists and is not a directory")
        if not os.access(path, os.W_OK | os.X_OK):
            raise argparse.ArgumentTypeError(f"{path} is not writable")
        return path
    _writable_from(path)
    return path


def output_file(text: str) -> Path:
    """A file to write: not a folder, in a folder that exists or can be made, writable."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} is a directory, not a file")
    if path.exists() and not os.access(path, os.W_OK):
        raise argparse.ArgumentTypeError(f"{path} is not writable")
    _writable_from(path)
    return path


def output_file_or_stdout(text: str) -> str | Path:
    return text if text == "-" else output_file(text)
