"""`pickfirst trace stats`: what each node, primitive and device did over a run.

Per node: ticks in which it was ticked, how often it returned SUCCESS, FAILURE,
RUNNING, the time spent in it (sum of its in-tick durations) and its mean and max
duration per tick. Per primitive: attempts, successes, failures by reason, success
rate, mean score. Per device operation: calls, errors, total, mean and max time.
"""
from __future__ import annotations

from collections import Counter, defaultdict
from typing import Any

from executive.trace.model import Trace, relative_time


def compute_stats(trace: Trace) -> dict[str, Any]:
    nodes: list[dict[str, Any]] = []
    for node in trace.nodes:
        counts: Counter = Counter()
        durations: list[float] = []
        for tick in trace.ticks:
            visit = tick.visits.get(node.id)
            if visit is None:
                continue
            counts[visit.status] += 1
            if visit.duration_s is not None:
                durations.append(visit.duration_s)
        ticks = sum(counts.values())
        nodes.append({
            "id": node.id, "name": node.name, "class": node.cls, "depth": node.depth, "ticks": ticks,
            "success": counts["SUCCESS"], "failure": counts["FAILURE"], "running": counts["RUNNING"],
            "invalid": counts["INVALID"],
            "time_s": round(sum(durations), 6) if durations else None,
            "mean_s": round(sum(durations) / len(durations), 6) if durations else None,
            "max_s": round(max(durations), 6) if durations else None,
        })

    primitives: dict[str, dict[str, Any]] = {}
    for e in trace.events:
        if e.get("type") != "attempt":
            continue
        p = primitives.setdefault(str(e.get("primitive")), {"attempts": 0, "successes": 0, "failures": 0,
                                                            "reasons": Counter(), "_scores": []})
        p["attempts"] += 1
        if e.get("success"):
            p["successes"] += 1
        else:
            p["failures"] += 1
        p["reasons"][str(e.get("reason"))] += 1
        if isinstance(e.get("score"), (int, float)):
            p["_scores"].append(float(e["score"]))
    for p in primitives.values():
        scores = p.pop("_scores")
        p["success_rate"] = round(p["successes"] / p["attempts"], 4) if p["attempts"] else None
        p["mean_score"] = round(sum(scores) / len(scores), 4) if scores else None
        p["reasons"] = dict(p["reasons"].most_common())
    rejected = Counter(str(e.get("primitive")) for e in trace.events if e.get("type") == "rejected")
    for name, n in rejected.items():
        primitives.setdefault(name, {"attempts": 0, "successes": 0, "failures": 0, "reasons": {},
                                     "success_rate": None, "mean_score": None})["rejected"] = n

    hal: dict[str, dict[str, Any]] = defaultdict(lambda: {"calls": 0, "errors": 0, "_d": []})
    for e in trace.events:
        if e.get("type") != "hal":
            continue
        h = hal[f"{e.get('device')}.{e.get('operation')}"]
        h["calls"] += 1
        h["errors"] += 1 if e.get("error") else 0
        h["_d"].append(float(e.get("duration_s") or 0.0))
    devices = {}
    for key in sorted(hal, key=lambda k: -sum(hal[k]["_d"])):
        h = hal[key]
        d = h.pop("_d")
        devices[key] = {**h, "time_s": round(sum(d), 6), "mean_s": round(sum(d) / len(d), 6),
                        "max_s": round(max(d), 6)}

    durations = [t.duration_s for t in trace.ticks]
    statuses = Counter(t.status for t in trace.ticks)
    run = {
        "ticks": len(trace.ticks), "statuses": dict(statuses),
        "span_s": round(relative_time(trace, trace.ticks[-1].t), 3) if trace.ticks else 0.0,
        "tick_mean_s": round(sum(durations) / len(durations), 6) if durations else None,
        "tick_max_s": round(max(durations), 6) if durations else None,
        "events": dict(Counter(str(e.get("type")) for e in trace.events)),
        "end": trace.end_status(), "complete": trace.complete,
        "run_id": trace.header.get("run_id"),
    }
    return {"run": run, "nodes": nodes, "primitives": primitives, "hal": devices}


def _ms(seconds: float | None) -> str:
    return "" if seconds is None else f"{seconds * 1000:.1f}"


def _table(headers: list[str], rows: list[list[str]], left: tuple[int, ...] = (0,)) -> list[str]:
    """Columns in `left` are left-aligned (names, text), the others right-aligned (numbers)."""
    widths = [max(len(h), *(len(r[k]) for r in rows)) if rows else len(h) for k, h in enumerate(headers)]

    def fmt(cells: list[str]) -> str:
        return "  ".join(c.ljust(w) if k in left else c.rjust(w)
                         for k, (c, w) in enumerate(zip(cells, widths))).rstrip()

    return [fmt(headers), fmt(["-" * w for w in widths])] + [fmt(r) for r in rows]


def format_stats(stats: dict[str, Any]) -> str:
    run = stats["run"]
    lines = [f"run {run.get('run_id') or '?'}: {run['ticks']} ticks over {run['span_s']:.2f} s "
             f"({', '.join(f'{k} {v}' for k, v in sorted(run['statuses'].items()))}); "
             f"tick mean {_ms(run['tick_mean_s'])} ms, max {_ms(run['tick_max_s'])} ms; end: {run['end']}", ""]
    lines.append("nodes")
    rows = [["  " * n["depth"] + n["name"], str(n["ticks"]), str(n["success"]), str(n["failure"]), str(n["running"]),
             "" if n["time_s"] is None else f"{n['time_s']:.3f}", _ms(n["mean_s"]), _ms(n["max_s"])]
            for n in stats["nodes"]]
    lines += _table(["node", "ticks", "success", "failure", "running", "time s", "mean ms", "max ms"], rows)
    lines.append("")
    lines.append("primitives")
    if stats["primitives"]:
        rows = []
        for name, p in sorted(stats["primitives"].items()):
            reasons = ", ".join(f"{r} {n}" for r, n in p["reasons"].items())
            rate = "" if p["success_rate"] is None else f"{p['success_rate'] * 100:.0f}%"
            rows.append([name, str(p["attempts"]), str(p["successes"]), str(p["failures"]), rate,
                         "" if p["mean_score"] is None else f"{p['mean_score']:.3f}", str(p.get("rejected", 0)),
                         reasons])
        lines += _table(["primitive", "attempts", "successes", "failures", "rate", "mean score", "rejected",
                         "outcomes"], rows, left=(0, 7))
    else:
        lines.append("(no attempts)")
    lines.append("")
    lines.append("HAL calls")
    if stats["hal"]:
        rows = [[k, str(h["calls"]), str(h["errors"]), f"{h['time_s']:.3f}", _ms(h["mean_s"]), _ms(h["max_s"])]
                for k, h in stats["hal"].items()]
        lines += _table(["device.operation", "calls", "errors", "time s", "mean ms", "max ms"], rows)
    else:
        lines.append("(none recorded)")
    lines.append("")
    lines.append("events: " + ", ".join(f"{k} {v}" for k, v in sorted(run["events"].items())))
    return "\n".join(lines) + "\n"
