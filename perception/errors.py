"""The one exception perception raises for bad input.

Perception would rather refuse than hand back a silently wrong map: a depth image in
the wrong units or a pose that is not rigid produces plausible-looking but wrong
heightmaps. Every input check raises `PerceptionInputError`, naming the input and what
was expected. It subclasses ValueError so callers that already catch ValueError keep
working.
"""
from __future__ import annotations


class PerceptionInputError(ValueError):
    """An input to a perception function has the wrong shape, dtype, range or structure."""
