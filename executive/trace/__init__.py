"""The trace tooling: recording a run's ticks and reading them back.

    recorder    TraceRecorder: writes runs/<id>/trace.jsonl as the tree ticks (format /2)
    hal_calls   the device proxies that record every HAL call and action
    artifacts   the pictures a trace refers to (affordance maps, recognition crops)
    model       reading a trace back: records, ticks, navigation (standard library only)
    schema      the record shapes as data, and a checker
    show        `pickfirst trace show`: the terminal replay
    stats       `pickfirst trace stats`
    html        `pickfirst trace html`: the self-contained viewer
    export      `pickfirst trace export`: Perfetto / chrome://tracing, py_trees_js

docs/trace-format.md is the format. The recorder's names are re-exported here lazily
(`from executive.trace import TraceRecorder`), so the readers (`model`, `show`, ...) load
without numpy or py_trees.
"""
from __future__ import annotations

from typing import Any

_RECORDER = {"TraceRecorder", "FORMAT", "read_trace", "summarise", "tree_structure", "preorder", "package_versions"}


def __getattr__(name: str) -> Any:
    if name in _RECORDER:
        from executive.trace import recorder

        return getattr(recorder, name)
    raise AttributeError(f"module 'executive.trace' has no attribute {name!r}")
