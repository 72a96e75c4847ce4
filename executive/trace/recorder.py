"""The run trace: `runs/<id>/trace.jsonl`, format `pickfirst.trace/2` (docs/trace-format.md).

One JSON object per line, written and flushed a line at a time so a trace is readable
up to its last whole line if the run dies: first a header (the tree's structure with
stable node ids, the deployment, versions), then per tick a `tick` record, with `event`
records (HAL calls, planner decisions, attempts, recognitions, placements, device
faults) written as they happen, and an `end` record when the run closes the trace.

A reactive tree ticks many times per attempt, and most ticks change nothing but the
running action's progress, so a tick record holds only what changed, as
BehaviorTree.CPP's transition log does: the attempt number, the visited node ids when
they differ from the previous tick's, and a `changes` entry for each visited node whose
status or feedback differs from what it last had (with when it returned), RUNNING
included; nodes started and stopped, blackboard keys written, artifacts.

The recorder is a py_trees visitor (which nodes were ticked, in order, and when) plus a
post-tick handler that writes the tick. It is built to cost little per tick: the line
is assembled from cached fragments, values are summarised only when a blackboard key
was written, and artifacts are drawn only in ticks that wrote the keys they show.
Reading traces back is `executive.trace.model` (no numpy or py_trees needed).
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import enum
import json
import logging
import time
from importlib import metadata
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import py_trees
from py_trees.blackboard import ActivityType, Blackboard
from py_trees.common import Status

from executive.trace.model import FORMAT, read_trace  # noqa: F401  (read_trace is part of this module's API)

log = logging.getLogger(__name__)

#: Elements kept of a list or tuple in a summary; longer ones become {"list": n, "head": [...]}.
SUMMARY_ITEMS = 8
#: Events carry small explicit lists (alternatives, candidates): keep more of them.
EVENT_ITEMS = 64
#: Arrays with more elements than this are summarised as shape and dtype, never dumped.
ARRAY_ITEMS = 4
SUMMARY_DEPTH = 4
STRING_CHARS = 200


def summarise(value: Any, max_items: int = SUMMARY_ITEMS, depth: int = 0) -> Any:
    """A compact, JSON-safe summary of a value: arrays become shape and dtype, long
    lists their length and first items, dataclasses their fields (with `_class`)."""
    if value is None or isinstance(value, (bool, int)):
        return value
    if isinstance(value, str):
        return value if len(value) <= STRING_CHARS else value[:STRING_CHARS] + "..."
    if isinstance(value, float):
        return float(f"{value:.9g}") if np.isfinite(value) else str(value)
    if isinstance(value, enum.Enum):
        return value.name
    if isinstance(value, np.generic):
        return summarise(value.item(), max_items, depth)
    if isinstance(value, np.ndarray):
        if value.size <= ARRAY_ITEMS:
            return [summarise(v, max_items, depth + 1) for v in value.reshape(-1).tolist()]
        return {"array": list(value.shape), "dtype": str(value.dtype)}
    if depth >= SUMMARY_DEPTH:
        return {"_class": type(value).__name__}
    if isinstance(value, dict):
        items = list(value.items())
        out = {str(k): summarise(v, max_items, depth + 1) for k, v in items[:max(max_items, 16)]}
        if len(items) > len(out):
            out["_more"] = len(items) - len(out)
        return out
    if isinstance(value, (list, tuple)):
        if len(value) <= max_items:
            return [summarise(v, max_items, depth + 1) for v in value]
        return {"list": len(value), "head": [summarise(v, max_items, depth + 1) for v in value[:3]]}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out = {"_class": type(value).__name__}
        for f in dataclasses.fields(value):
            out[f.name] = summarise(getattr(value, f.name, None), max_items, depth + 1)
        return out
    return {"_class": type(value).__name__, "repr": repr(value)[:120]}


def _jsonable(value: Any) -> Any:
    """Summaries for event data (kept for callers of the first recorder)."""
    return summarise(value, EVENT_ITEMS)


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
    """Collects the nodes ticked in one tick, in visiting order, with the time each returned."""

    def __init__(self) -> None:
        super().__init__(full=False)
        self.visited: list[tuple[py_trees.behaviour.Behaviour, float]] = []
        self._append = self.visited.append
        self._now = time.perf_counter

    def run(self, behaviour: py_trees.behaviour.Behaviour) -> None:
        self._append((behaviour, self._now()))


# activity items carry the type as its string value
_WRITES = {ActivityType.WRITE.value: "write", ActivityType.INITIALISED.value: "init", ActivityType.UNSET.value: "unset"}
_RUNNING = Status.RUNNING


class TraceRecorder:
    """Attach to a BehaviourTree: writes the header now, a record after every tick.

    `artifacts`: a directory (relative paths in the trace are taken from the trace's
    directory) for PNGs drawn from blackboard values, True for `<trace dir>/artifacts`,
    or None for none. `blackboard`: record blackboard writes (py_trees' activity stream).
    """

    def __init__(self, path: Path, tree: py_trees.trees.BehaviourTree, header: dict[str, Any],
                 clock=None, *, artifacts: Path | bool | None = None, blackboard: bool = True,
                 attempt=None) -> None:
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
        self._tick_started_mono = 0.0
        self._running: dict[int, py_trees.behaviour.Behaviour] = {}
        self._fragments: dict[tuple[int, Status, str], str] = {}
        self._last: dict[int, tuple[Status, str]] = {}  # each node's status and feedback when last recorded
        self._last_visited: list[int] = []
        self._attempt = attempt  # () -> the attempt number the tick belongs to, or None
        self._tick_events: list[tuple[str, dict[str, Any]]] = []
        self.ticks = 0
        self._own_stream = False
        if blackboard:
            if Blackboard.activity_stream is None:
                Blackboard.enable_activity_stream(maximum_size=1_000_000)
                self._own_stream = True
            Blackboard.activity_stream.clear()
        self._blackboard = blackboard
        self._artifacts = None
        if artifacts:
            from executive.trace.artifacts import ArtifactRenderer  # cv2 only when drawing

            folder = self.path.parent / "artifacts" if artifacts is True else Path(artifacts)
            self._artifacts = ArtifactRenderer(folder, self.path.parent)
        self.started_monotonic = time.monotonic()
        self._write({
            "kind": "header", "format": FORMAT,
            "started_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(),
            "started_monotonic": self.started_monotonic,
            "versions": package_versions(),
            "tree": self.nodes,
            **_jsonable(header),
        })

    # -- writing ------------------------------------------------------------------------
    def _write(self, record: dict[str, Any]) -> None:
        self._write_line(json.dumps(record, separators=(",", ":")))

    def _write_line(self, line: str) -> None:
        if self._file.closed:
            return
        self._file.write(line + "\n")
        self._file.flush()

    def _pre_tick(self, tree: py_trees.trees.BehaviourTree) -> None:
        self._visitor.visited.clear()
        self._tick_started_mono = time.monotonic()
        self._tick_started = time.perf_counter()

    def _fragment(self, node_id: int, status: Status, feedback: str) -> str:
        key = (node_id, status, feedback)
        frag = self._fragments.get(key)
        if frag is None:
            frag = '[%d,"%s",%s,' % (node_id, status.name, json.dumps(feedback))
            if len(self._fragments) > 50_000:  # feedback that changes every tick: don't grow for ever
                self._fragments.clear()
            self._fragments[key] = frag
        return frag

    def _post_tick(self, tree: py_trees.trees.BehaviourTree) -> None:
        end = time.perf_counter()
        self.ticks += 1
        start = self._tick_started
        ids, fragment, fragments, last = self._ids, self._fragment, self._fragments, self._last
        parts = []
        visited: list[int] = []
        ends: list[int] = []
        running: dict[int, py_trees.behaviour.Behaviour] = {}
        for node, at in self._visitor.visited:
            i = ids.get(node.id)
            if i is None:  # added to the tree after the header was written: not in this trace
                continue
            visited.append(i)
            end_us = int((at - start) * 1e6)
            ends.append(end_us)
            status, feedback = node.status, node.feedback_message
            before = last.get(i)
            if before is None or before[0] is not status or before[1] != feedback:
                last[i] = (status, feedback)
                frag = fragments.get((i, status, feedback)) or fragment(i, status, feedback)
                parts.append(f"{frag}{end_us}]")
            if status is _RUNNING:
                running[i] = node
        self._visitor.visited.clear()
        started = [i for i in running if i not in self._running]
        stopped = []
        for i, node in self._running.items():
            if i not in running:
                if node.status is _RUNNING:  # still running, not ticked this time
                    running[i] = node
                else:
                    stopped.append([i, node.status.name])
        self._running = running
        clock = None if self.clock is None else self.clock.now()
        attempt = None if self._attempt is None else self._attempt()
        line = ('{"kind":"tick","tick":%d,"attempt":%s,"t_start":%r,"t":%r,"clock":%s,"duration_s":%r,"status":"%s"'
                % (self.ticks, "null" if attempt is None else int(attempt), self._tick_started_mono,
                   self._tick_started_mono + (end - start), "null" if clock is None else repr(float(clock)),
                   round(end - start, 6), tree.root.status.name))
        if visited != self._last_visited:
            line += ',"visited":[' + ",".join(map(str, visited)) + "]"
            self._last_visited = visited
        if parts:
            line += ',"changes":[' + ",".join(parts) + "]"
        line += ',"end_us":[' + ",".join(map(str, ends)) + "]"
        if started:
            line += ',"started":' + json.dumps(started)
        if stopped:
            line += ',"stopped":' + json.dumps(stopped)
        writes = self._blackboard_writes()
        if writes:
            line += ',"blackboard":' + json.dumps(
                [{"key": k, "op": _WRITES[item.activity_type], "by": item.client_name,
                  "value": None if item.activity_type == ActivityType.UNSET.value else summarise(item.current_value)}
                 for k, item in writes.items()], separators=(",", ":"))
        if self._artifacts is not None and writes:
            made = self._artifacts.render(self.ticks, set(writes), Blackboard.storage, self._tick_events)
            if made:
                line += ',"artifacts":' + json.dumps(made, separators=(",", ":"))
        self._tick_events = []
        self._write_line(line + "}")

    def _blackboard_writes(self) -> dict[str, Any]:
        stream = Blackboard.activity_stream if self._blackboard else None
        if stream is None or not stream.data:
            return {}
        writes = {}
        for item in stream.data:
            if item.activity_type in _WRITES:
                writes[item.key] = item  # the last write of a key in this tick
        stream.clear()
        return writes

    # -- events -------------------------------------------------------------------------
    def event(self, kind: str, **data: Any) -> None:
        """An event during the current tick (decision, attempt, fault, ...)."""
        if kind in ("attempt", "decision", "rejected"):
            self._tick_events.append((kind, data))
        self._write({"kind": "event", "tick": self.ticks + 1, "type": kind, "t": time.monotonic(),
                     **_jsonable(data)})

    def hal_call(self, device: str, role: str, operation: str, args: tuple, kwargs: dict[str, Any],
                 duration_s: float, result: Any = None, error: BaseException | None = None,
                 ended: str | None = None) -> None:
        """One public call on a device, or one action when it is done (`ended`: how);
        recorded by the proxies of `trace_devices`."""
        record: dict[str, Any] = {"kind": "event", "tick": self.ticks + 1, "type": "hal", "t": time.monotonic(),
                                  "device": device, "role": role, "operation": operation,
                                  "duration_s": round(duration_s, 6)}
        if ended is not None:
            record["action"] = ended
        if args:
            record["args"] = summarise(list(args))
        if kwargs:
            record["kwargs"] = summarise(kwargs)
        if error is None:
            record["result"] = summarise(result)
        else:
            record["error"] = type(error).__name__
            record["detail"] = str(error)[:300]
        self._write(record)

    def trace_devices(self, cell):
        """A copy of `cell` whose devices record each public call as a `hal` event
        (the ground-truth device, which only scores a simulated run, is left out)."""
        from executive.trace.hal_calls import traced_cell

        return traced_cell(cell, self.hal_call)

    def close(self, status: str | None = None) -> None:
        """Write the `end` record and close the file (idempotent)."""
        if self._file.closed:
            return
        self._write({"kind": "end", "ticks": self.ticks, "t": time.monotonic(), "status": status})
        self._file.close()
        if self._own_stream:
            Blackboard.disable_activity_stream()
            self._own_stream = False
