"""Traces in other tools' formats: Chrome trace events (Perfetto, chrome://tracing) and
py_trees_js snapshots.

Chrome trace-event JSON (`{"traceEvents": [...]}`, timestamps in microseconds from the
start of the run): thread "tree" holds one complete (`X`) event per tick and, nested
inside it, one per ticked node (a composite spans its children), so the trace opens
as a flame chart of the tree; thread "HAL" holds one `X` event per device call;
thread "events" holds decisions, attempts, recognitions, placements and faults as
instant (`i`) events with their data as `args`.

py_trees_js: a list with one snapshot per tick, each of the form py_trees_js renders
(`timestamp`, `behaviours` keyed by id with `id`, `status`, `name`, `colour`,
`children`, `data`; `visited_path`; `blackboard` with `behaviours` and `data`;
`activity`). Nodes not ticked in a tick are INVALID in its snapshot.
"""
from __future__ import annotations

import datetime as _dt
import html
from typing import Any

from executive.trace.model import Trace

PID = 1
TID_TREE, TID_HAL, TID_EVENTS = 1, 2, 3
PY_TREES_JS_COLOURS = {"sequence": "#FFA500", "selector": "#00FFFF", "parallel": "#FFFF00",
                       "decorator": "#DDDDDD", "behaviour": "#555555"}


def _us(seconds: float) -> int:
    """Whole microseconds: integer arithmetic keeps nested spans exactly nested."""
    return int(round(seconds * 1e6))


def chrome_trace(trace: Trace) -> dict[str, Any]:
    t0 = trace.started_monotonic
    name = f"pickfirst {trace.header.get('run_id') or trace.path.parent.name}"
    events: list[dict[str, Any]] = [
        {"ph": "M", "name": "process_name", "pid": PID, "tid": 0, "args": {"name": name}},
        {"ph": "M", "name": "thread_name", "pid": PID, "tid": TID_TREE, "args": {"name": "tree"}},
        {"ph": "M", "name": "thread_name", "pid": PID, "tid": TID_HAL, "args": {"name": "HAL"}},
        {"ph": "M", "name": "thread_name", "pid": PID, "tid": TID_EVENTS, "args": {"name": "events"}},
    ]
    for tick in trace.ticks:
        start = _us(tick.start - t0)
        events.append({"ph": "X", "name": f"tick {tick.tick}", "cat": "tick", "pid": PID, "tid": TID_TREE,
                       "ts": start, "dur": _us(tick.duration_s), "args": {"status": tick.status, "clock": tick.clock}})
        visits = sorted(tick.visits.values(), key=lambda v: (v.start_us or 0, -(v.end_us or 0)))
        for v in visits:
            if v.start_us is None or v.end_us is None:
                continue
            node = trace.nodes[v.id]
            events.append({"ph": "X", "name": node.name, "cat": node.kind, "pid": PID, "tid": TID_TREE,
                           "ts": start + v.start_us, "dur": max(v.end_us - v.start_us, 0),
                           "args": {"id": v.id, "status": v.status, "feedback": v.feedback, "class": node.cls}})
    for e in trace.events:
        kind = e.get("type")
        args = {k: v for k, v in e.items() if k not in ("kind", "type", "t")}
        if kind == "hal":
            duration = float(e.get("duration_s") or 0.0)
            events.append({"ph": "X", "name": f"{e.get('device')}.{e.get('operation')}", "cat": "hal",
                           "pid": PID, "tid": TID_HAL, "ts": _us(float(e["t"]) - duration - t0),
                           "dur": _us(duration), "args": args})
        else:
            events.append({"ph": "i", "s": "t", "name": str(kind), "cat": "event", "pid": PID, "tid": TID_EVENTS,
                           "ts": _us(float(e.get("t", t0)) - t0), "args": args})
    return {"traceEvents": events, "displayTimeUnit": "ms",
            "otherData": {"format": trace.header.get("format"), "run_id": trace.header.get("run_id"),
                          "started_utc": trace.header.get("started_utc"), "end": trace.end_status()}}


def _epoch(trace: Trace) -> float | None:
    try:
        return _dt.datetime.fromisoformat(str(trace.header["started_utc"])).timestamp()
    except (KeyError, ValueError):
        return None


def pytrees_js_snapshots(trace: Trace) -> list[dict[str, Any]]:
    from executive.trace.show import brief

    epoch = _epoch(trace)
    out = []
    for tick in trace.ticks:
        behaviours = {}
        for node in trace.nodes:
            visit = tick.visits.get(node.id)
            behaviours[str(node.id)] = {
                "id": str(node.id),
                "status": visit.status if visit is not None else "INVALID",
                "name": node.name,
                "colour": PY_TREES_JS_COLOURS.get(node.kind, "#555555"),
                "children": [str(c) for c in node.children],
                "data": {"Type": node.cls, "Feedback": visit.feedback if visit is not None else ""},
            }
        board = trace.blackboard_at(tick.index)
        writers: dict[str, dict[str, str]] = {}
        for key, entry in board.items():
            writer = next((str(n.id) for n in trace.nodes if n.name == entry.get("by")), None)
            if writer is not None:
                writers.setdefault(writer, {})[key] = "w"
        relative = tick.t - trace.started_monotonic
        out.append({
            "timestamp": (epoch + relative) if epoch is not None else relative,
            "tick": tick.tick,
            "behaviours": behaviours,
            "visited_path": [str(i) for i in tick.visits],
            "blackboard": {"behaviours": writers, "data": {k: brief(v.get("value")) for k, v in board.items()}},
            "activity": [f"<text style='color: blue;'>{html.escape(str(w.get('by')))} wrote "
                         f"{html.escape(str(w.get('key')))}</text>" for w in tick.blackboard],
        })
    return out
