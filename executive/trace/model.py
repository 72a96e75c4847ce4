"""Reading a `pickfirst.trace/2` (or `/1`) file back: records, a tick-by-tick model, navigation.

Only the standard library: `pickfirst trace ...` loads a trace without numpy, py_trees
or the simulator. `read_trace` gives the raw records (every whole line; a torn last
line is skipped), `load_trace` a `Trace` with per-tick node visits (start and end
offsets from the visiting order), events grouped by tick and the blackboard at any
tick. The navigation functions (`step`, `next_failure`, `visible_nodes`, ...) are
pure, so the terminal replay and the HTML viewer share one tested meaning of
"next failure" and "filter".
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

FORMAT = "pickfirst.trace/2"
FORMATS = ("pickfirst.trace/1", FORMAT)  # what load_trace reads: /1 records every visit in full
STATUSES = ("SUCCESS", "FAILURE", "RUNNING", "INVALID")
TRACE_FILE = "trace.jsonl"


class TraceError(Exception):
    """A trace that cannot be read at all (missing file, no header)."""


def read_trace(path: Path | str) -> list[dict[str, Any]]:
    """All whole records of a trace; a torn last line (a crash mid-write) and corrupt lines
    in the middle are skipped (`load_trace` says which)."""
    return _read(Path(path))[0]


def _read(path: Path) -> tuple[list[dict[str, Any]], bool, list[int]]:
    """Records, whether the last line is torn, and the numbers (1-based) of the corrupt
    lines before it: a line that does not parse is skipped, the lines after it are read."""
    records: list[dict[str, Any]] = []
    bad: list[int] = []
    last = 0
    with path.open("rb") as f:
        for number, raw in enumerate(f, start=1):
            last = number
            try:
                record = json.loads(raw)
            except (json.JSONDecodeError, UnicodeDecodeError):
                record = None
            if not isinstance(record, dict):
                bad.append(number)
                continue
            records.append(record)
    torn = bool(bad) and bad[-1] == last
    return records, torn, bad[:-1] if torn else bad


@dataclass
class Node:
    id: int
    name: str
    cls: str
    kind: str
    memory: bool | None
    parent: int | None
    children: list[int]
    depth: int = 0


@dataclass
class Visit:
    """One node's tick within a tick: its status, feedback and when it ran (microseconds
    from the tick's start; None in traces written before per-node timing)."""

    id: int
    status: str
    feedback: str
    start_us: int | None = None
    end_us: int | None = None

    @property
    def duration_s(self) -> float | None:
        if self.start_us is None or self.end_us is None:
            return None
        return max(self.end_us - self.start_us, 0) / 1e6


@dataclass
class Tick:
    index: int  # position in Trace.ticks, 0-based
    tick: int  # the tick number, 1-based
    t_start: float | None
    t: float
    clock: float | None
    duration_s: float
    status: str
    visits: dict[int, Visit]  # in visiting order (post-order: children before parents)
    attempt: int | None = None  # the attempt cycle the tick belongs to (format /2)
    started: list[int] = field(default_factory=list)
    stopped: list[tuple[int, str]] = field(default_factory=list)
    blackboard: list[dict[str, Any]] = field(default_factory=list)
    artifacts: list[dict[str, Any]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)

    @property
    def start(self) -> float:
        return self.t_start if self.t_start is not None else self.t - self.duration_s

    def failed(self, nodes: Iterable[int] | None = None) -> bool:
        """The root failed (or, given node ids, one of them failed), a fault happened, or
        a pick attempt failed (a failed alternative before a successful one included)."""
        if nodes is None:
            return self.status == "FAILURE" or any(
                e.get("type") == "fault" or (e.get("type") == "hal" and e.get("error"))
                or (e.get("type") == "attempt" and e.get("success") is False) for e in self.events)
        return any(self.visits[i].status == "FAILURE" for i in nodes if i in self.visits)


@dataclass
class Trace:
    path: Path
    header: dict[str, Any]
    nodes: list[Node]
    ticks: list[Tick]
    events: list[dict[str, Any]]  # every event record, in file order
    pending_events: list[dict[str, Any]]  # events after the last whole tick (a run that died mid-tick)
    end: dict[str, Any] | None  # the closing record; None if the run died or is still going
    torn: bool  # the file ended with a torn line
    corrupt_lines: list[int] = field(default_factory=list)  # lines in the middle that did not parse (skipped)

    @property
    def run_dir(self) -> Path:
        return self.path.parent

    @property
    def started_monotonic(self) -> float:
        value = self.header.get("started_monotonic")
        if value is not None:
            return float(value)
        return self.ticks[0].start if self.ticks else 0.0

    @property
    def complete(self) -> bool:
        return self.end is not None

    def node(self, node_id: int) -> Node:
        return self.nodes[node_id]

    def index_of_tick(self, tick_number: int) -> int:
        """The index of tick number `tick_number`; negative numbers count from the end (-1 = last)."""
        if not self.ticks:
            raise IndexError("the trace has no ticks")
        if tick_number < 0:
            index = len(self.ticks) + tick_number
        else:
            index = next((t.index for t in self.ticks if t.tick == tick_number), -1)
        if not 0 <= index < len(self.ticks):
            raise IndexError(f"no tick {tick_number} (the trace has ticks {self.ticks[0].tick}..{self.ticks[-1].tick})")
        return index

    def blackboard_at(self, index: int) -> dict[str, dict[str, Any]]:
        """Every key's last written value summary up to and including tick `index`, with
        `tick` (when it was written), `by` (the writer) and `op`; unset keys are dropped."""
        state: dict[str, dict[str, Any]] = {}
        for tick in self.ticks[: index + 1]:
            for entry in tick.blackboard:
                if entry.get("op") == "unset":
                    state.pop(entry["key"], None)
                else:
                    state[entry["key"]] = {**entry, "tick": tick.tick}
        return dict(sorted(state.items()))

    def ancestors(self, node_id: int) -> list[int]:
        out = []
        parent = self.nodes[node_id].parent
        while parent is not None:
            out.append(parent)
            parent = self.nodes[parent].parent
        return out

    def end_status(self) -> str:
        if self.end is not None:
            return str(self.end.get("status") or "ended") + self._damage()
        return "no end record (the run died or is still going)" + (", torn last line" if self.torn else "") \
            + self._damage()

    def _damage(self) -> str:
        if not self.corrupt_lines:
            return ""
        n = len(self.corrupt_lines)
        shown = ", ".join(map(str, self.corrupt_lines[:5])) + (", ..." if n > 5 else "")
        return f"; {n} corrupt line{'s' if n > 1 else ''} skipped (line {shown})"


def load_trace(path: Path | str) -> Trace:
    """A trace file (or a run directory holding `trace.jsonl`) as a `Trace`."""
    path = Path(path)
    if path.is_dir():
        path = path / TRACE_FILE
    if not path.exists():
        raise TraceError(f"no trace at {path}")
    records, torn, corrupt = _read(path)
    if not records or records[0].get("kind") != "header":
        raise TraceError(f"{path}: not a pickfirst trace (no header on the first line)")
    header = records[0]
    fmt = header.get("format")
    if fmt not in FORMATS:
        raise TraceError(f"{path}: format {fmt!r}, this version reads {' and '.join(map(repr, FORMATS))}")
    changes = _Changes() if fmt == FORMAT else None
    nodes = _nodes(header.get("tree", []))
    order, size = _preorder(nodes)
    ticks: list[Tick] = []
    events: list[dict[str, Any]] = []
    by_tick: dict[int, list[dict[str, Any]]] = {}
    end = None
    for record in records[1:]:
        kind = record.get("kind")
        if kind == "tick":
            if changes is not None:
                record = changes.as_visits(record)
            ticks.append(_tick(record, len(ticks), order, size))
        elif kind == "event":
            events.append(record)
            by_tick.setdefault(int(record.get("tick", 0)), []).append(record)
        elif kind == "end":
            end = record
    numbers = set()
    for tick in ticks:
        tick.events = by_tick.get(tick.tick, [])
        numbers.add(tick.tick)
    pending = [e for e in events if int(e.get("tick", 0)) not in numbers]
    return Trace(path=path, header=header, nodes=nodes, ticks=ticks, events=events, pending_events=pending,
                 end=end, torn=torn, corrupt_lines=corrupt)


def _nodes(tree: list[dict[str, Any]]) -> list[Node]:
    nodes = [Node(id=int(n["id"]), name=str(n.get("name", n["id"])), cls=str(n.get("class", "")),
                  kind=str(n.get("kind", "behaviour")), memory=n.get("memory"), parent=n.get("parent"),
                  children=[int(c) for c in n.get("children", [])]) for n in tree]
    nodes.sort(key=lambda n: n.id)
    if [n.id for n in nodes] != list(range(len(nodes))):
        raise TraceError("header: node ids must be 0..N-1")
    for node in nodes:
        depth, parent = 0, node.parent
        while parent is not None:
            depth += 1
            parent = nodes[parent].parent
        node.depth = depth
    return nodes


def _preorder(nodes: list[Node]) -> tuple[dict[int, int], dict[int, int]]:
    """Each node's pre-order position and subtree size: `a` is a descendant of `x`
    exactly when order[x] < order[a] < order[x] + size[x]."""
    order: dict[int, int] = {}
    size: dict[int, int] = {}
    roots = [n.id for n in nodes if n.parent is None]
    stack = list(reversed(roots))
    while stack:
        i = stack.pop()
        order[i] = len(order)
        stack.extend(reversed(nodes[i].children))
    for node in sorted(nodes, key=lambda n: -order.get(n.id, 0)):
        size[node.id] = 1 + sum(size.get(c, 1) for c in node.children)
    return order, size


class _Changes:
    """Format /2 keeps only what changed; this replays it into /1's full visits."""

    def __init__(self) -> None:
        self.visited: list[int] = []
        self.last: dict[int, tuple[str, str]] = {}

    def as_visits(self, record: dict[str, Any]) -> dict[str, Any]:
        if "visited" in record:
            self.visited = [int(i) for i in record["visited"]]
        when: dict[int, int] = {}
        for change in record.get("changes", []):
            i, status, feedback, end_us = int(change[0]), str(change[1]), str(change[2] or ""), change[3]
            self.last[i] = (status, feedback)
            when[i] = end_us
        ends = record.get("end_us")
        if not isinstance(ends, list) or len(ends) != len(self.visited):
            ends = [when.get(i) for i in self.visited]
        nodes = []
        for i, end_us in zip(self.visited, ends):
            status, feedback = self.last.get(i, ("INVALID", ""))
            nodes.append({"id": i, "status": status, "feedback": feedback, "end_us": end_us})
        return {**record, "nodes": nodes}


def _tick(record: dict[str, Any], index: int, order: dict[int, int], size: dict[int, int]) -> Tick:
    visits: dict[int, Visit] = {}
    raw = record.get("nodes", [])
    seq = [Visit(int(n["id"]), str(n.get("status", "INVALID")), str(n.get("feedback") or ""), None, n.get("end_us"))
           for n in raw]
    # Visits come in post-order (a node after its visited descendants): a node started
    # when the visit before its block of descendants ended.
    if all(v.end_us is not None for v in seq):
        stack: list[tuple[int, int]] = []  # (node id, index where its block starts)
        for k, v in enumerate(seq):
            start = k
            lo, hi = order.get(v.id, 0), order.get(v.id, 0) + size.get(v.id, 1)
            while stack and lo < order.get(stack[-1][0], -1) < hi:
                start = stack.pop()[1]
            stack.append((v.id, start))
            v.start_us = seq[start - 1].end_us if start > 0 else 0
    for v in seq:
        visits[v.id] = v
    return Tick(
        index=index, tick=int(record["tick"]), t_start=record.get("t_start"), t=float(record.get("t", 0.0)),
        clock=record.get("clock"), duration_s=float(record.get("duration_s", 0.0)),
        status=str(record.get("status", "INVALID")), visits=visits, attempt=record.get("attempt"),
        started=[int(i) for i in record.get("started", [])],
        stopped=[(int(i), str(s)) for i, s in record.get("stopped", [])],
        blackboard=list(record.get("blackboard", [])), artifacts=list(record.get("artifacts", [])),
    )


# -- navigation (pure functions of a trace and a tick index) ----------------------------

def step(trace: Trace, index: int, delta: int) -> int:
    """`delta` ticks forward (or back), clamped to the trace."""
    if not trace.ticks:
        return 0
    return max(0, min(len(trace.ticks) - 1, index + delta))


def next_failure(trace: Trace, index: int, nodes: Iterable[int] | None = None) -> int | None:
    """The next tick after `index` that failed (see `Tick.failed`), or None."""
    ids = None if nodes is None else list(nodes)
    for tick in trace.ticks[index + 1:]:
        if tick.failed(ids):
            return tick.index
    return None


def prev_failure(trace: Trace, index: int, nodes: Iterable[int] | None = None) -> int | None:
    ids = None if nodes is None else list(nodes)
    for tick in reversed(trace.ticks[:max(index, 0)]):
        if tick.failed(ids):
            return tick.index
    return None


def matching_nodes(trace: Trace, pattern: str) -> list[int]:
    """Ids of the nodes whose name or class contains `pattern` (case-insensitive)."""
    p = pattern.strip().lower()
    if not p:
        return [n.id for n in trace.nodes]
    return [n.id for n in trace.nodes if p in n.name.lower() or p in n.cls.lower()]


def visible_nodes(trace: Trace, pattern: str) -> set[int]:
    """What a filtered tree shows: the matching nodes and their ancestors (for context)."""
    out: set[int] = set()
    for i in matching_nodes(trace, pattern):
        out.add(i)
        out.update(trace.ancestors(i))
    return out


def relative_time(trace: Trace, t: float) -> float:
    return t - trace.started_monotonic
