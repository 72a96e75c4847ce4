"""argparse `type=` checkers shared by the sub-commands: a bad number is a usage error
(exit 2, argparse's message), never a traceback."""
from __future__ import annotations

import argparse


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
