"""The run trace: `runs/<id>/trace.jsonl`, format `pickfirst.trace/1` (docs/trace-format.md).

One JSON object per line, written and flushed a line at a time so a trace is readable
up to its last whole line if the run dies: first a header (the tree's structure with
stable node ids, the deployment, versions), then per tick a `tick` record (each
visited node's status and feedback), with `event` records (planner decisions,
attempts, recognitions, placements, device faults) written as they happen.
"""
from __future__ import annotations

import datetime as _dt
import json
import time
from importlib import metadata
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import py_trees

FORMAT = "pickfirst.trace/1"


def _jsonable(value: Any) -> Any:
    """Compact, JSON-safe summaries: arrays become their shape and dtype, never their data."""
    if isinstance(value, (str, int, bool)) or value is None:
        return value
    if isinstance(value, float):
        return value if np.isfinite(value) else str(value)
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, np.ndarray):
        if value.size <= 4:
            return [_jsonable(v) for v in value.reshape(-1).tolist()]
        return {"array": list(value.shape), "dtype": str(value.dtype)}
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return repr(value)[:200]


def _kind(node: py_trees.behaviour.Behaviour) -> str:
    if isinstance(node, py_trees.composites.Sequence):
        return "sequence"
    if isinstance(node, py_trees.composites.Selector):
        return "selector"
    if isinstance(node, py_trees.composites.Parallel):
        return "parallel"
    if isinstance(node, py_trees.decorators.Decorator):
        return "decorator"
    return "behaviour"


def preorder(root: py_trees.behaviour.Behaviour) -> list[py_trees.behaviour.Behaviour]:
    """Root first, then each child's subtree in order (py_trees' iterate() is post-order)."""
    out, stack = [], [root]
    while stack:
        node = stack.pop()
        out.append(node)
        stack.extend(reversed(node.children))
    return out


def tree_structure(root: py_trees.behaviour.Behaviour) -> tuple[list[dict[str, Any]], dict[Any, int]]:
    """Nodes depth-first, root first, with ids 0..N-1 (stable for a given tree shape)."""
    order = preorder(root)
    ids: dict[Any, int] = {node.id: i for i, node in enumerate(order)}
    nodes: list[dict[str, Any]] = []
    for node in order:
        nodes.append({
            "id": ids[node.id],
            "name": node.name,
            "class": type(node).__name__,
            "kind": _kind(node),
            "memory": getattr(node, "memory", None),
            "parent": ids[node.parent.id] if node.parent is not None else None,
            "children": [ids[c.id] for c in node.children],
        })
    return nodes, ids


def package_versions() -> dict[str, str]:
    out = {}
    for dist in ("pickfirst", "py_trees", "pybullet", "numpy", "opencv-python-headless", "torch"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


class _TickVisitor(py_trees.visitors.VisitorBase):
    """Collects the nodes visited in one tick, in visiting order."""

    def __init__(self) -> None:
        super().__init__(full=False)
        self.visited: list[py_trees.behaviour.Behaviour] = []

    def initialise(self) -> None:
        self.visited = []

    def run(self, behaviour: py_trees.behaviour.Behaviour) -> None:
        self.visited.append(behaviour)


class TraceRecorder:
    """Attach to a BehaviourTree: writes the header now, a record after every tick."""

    def __init__(self, path: Path, tree: py_trees.trees.BehaviourTree, header: dict[str, Any],
                 clock=None) -> None:
        self.path = Path(path)
        self.tree = tree
        self.clock = clock
        self._file: TextIO = self.path.open("w", encoding="utf-8")
        self.nodes, self._ids = tree_structure(tree.root)
        self._visitor = _TickVisitor()
        tree.add_visitor(self._visitor)
        tree.add_pre_tick_handler(self._pre_tick)
        tree.add_post_tick_handler(self._post_tick)
        self._tick_started = 0.0
        self.ticks = 0
        self._write({
            "kind": "header", "format": FORMAT,
            "started_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(),
            "started_monotonic": time.monotonic(),
            "versions": package_versions(),
            "tree": self.nodes,
            **_jsonable(header),
        })

    def _write(self, record: dict[str, Any]) -> None:
        if self._file.closed:
            return
        self._file.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._file.flush()

    def _pre_tick(self, tree: py_trees.trees.BehaviourTree) -> None:
        self._tick_started = time.monotonic()

    def _post_tick(self, tree: py_trees.trees.BehaviourTree) -> None:
        self.ticks += 1
        now = time.monotonic()
        self._write({
            "kind": "tick", "tick": self.ticks, "t": now,
            "clock": None if self.clock is None else self.clock.now(),
            "duration_s": round(now - self._tick_started, 6),
            "status": tree.root.status.name,
            "nodes": [{"id": self._ids[n.id], "status": n.status.name, "feedback": n.feedback_message}
                      for n in self._visitor.visited],
        })

    def event(self, kind: str, **data: Any) -> None:
        """An event during the current tick (decision, attempt, fault, ...)."""
        self._write({"kind": "event", "tick": self.ticks + 1, "type": kind, "t": time.monotonic(),
                     **_jsonable(data)})

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


def read_trace(path: Path) -> list[dict[str, Any]]:
    """All whole records of a trace; a torn last line (a crash mid-write) is skipped."""
    records = []
    with Path(path).open(encoding="utf-8") as f:
        for line in f:
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                break
    return records
