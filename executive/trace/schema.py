"""The record shapes of `pickfirst.trace/2` (and /1) as data, and a checker (docs/trace-format.md).

`validate_record(record)` lists what is wrong with one record (empty when it is
well-formed); `validate_trace(records)` also checks the order: a header first, tick
numbers 1, 2, 3, ..., visited node ids from the header's tree, events belonging to a
tick that exists (or to the one that was running when the file ends), an `end`
record last if there is one. Unknown extra fields are allowed (readers ignore them).
"""
from __future__ import annotations

from typing import Any, Iterable

STATUSES = ("SUCCESS", "FAILURE", "RUNNING", "INVALID")
NODE_KINDS = ("selector", "sequence", "parallel", "decorator", "behaviour")
BLACKBOARD_OPS = ("init", "write", "unset")

NUMBER = (int, float)
ANY = object

#: field -> allowed types (None in the tuple: null allowed); "required" and "optional" per record kind.
HEADER = {
    "required": {"kind": (str,), "format": (str,), "started_utc": (str,), "started_monotonic": NUMBER,
                 "versions": (dict,), "tree": (list,)},
    "optional": {"deployment": (dict,), "task": (dict,), "run_id": (str,)},
}
TREE_NODE = {
    "required": {"id": (int,), "name": (str,), "class": (str,), "kind": (str,), "parent": (int, None),
                 "children": (list,)},
    "optional": {"memory": (bool, None)},
}
TICK = {  # format /2: what changed; /1 has `nodes` (every visit in full) instead of visited/changes
    "required": {"kind": (str,), "tick": (int,), "t": NUMBER, "duration_s": NUMBER, "status": (str,)},
    "optional": {"t_start": NUMBER, "clock": (int, float, None), "started": (list,), "stopped": (list,),
                 "blackboard": (list,), "artifacts": (list,), "attempt": (int, None), "visited": (list,),
                 "changes": (list,), "end_us": (list,), "nodes": (list,)},
}
VISIT = {
    "required": {"id": (int,), "status": (str,), "feedback": (str,)},
    "optional": {"end_us": (int,)},
}
BLACKBOARD_ENTRY = {
    "required": {"key": (str,), "op": (str,), "by": (str,)},
    "optional": {"value": ANY},
}
ARTIFACT = {
    "required": {"kind": (str,)},
    "optional": {"path": (str,), "caption": (str,), "error": (str,)},
}
EVENT = {
    "required": {"kind": (str,), "tick": (int,), "type": (str,), "t": NUMBER},
    "optional": {},
}
#: fields each event type must carry, beyond EVENT's
EVENT_TYPES = {
    "hal": ("device", "role", "operation", "duration_s"),
    "decision": ("considered", "suppressed", "alternatives"),
    "attempt": ("primitive", "success", "reason"),
    "rejected": ("primitive", "reason"),
    "recognition": ("name", "confidence"),
    "place": ("bin", "name", "confirmed"),
    "fault": ("node", "device", "operation", "error"),
    "scale_unsettled": ("node", "scale", "grams", "waited_s"),
}
END = {
    "required": {"kind": (str,), "ticks": (int,), "t": NUMBER},
    "optional": {"status": (str, None)},
}
RECORDS = {"header": HEADER, "tick": TICK, "event": EVENT, "end": END}


def _type_ok(value: Any, allowed: tuple) -> bool:
    if allowed is ANY:
        return True
    if value is None:
        return None in allowed
    if isinstance(value, bool) and bool not in allowed:
        return False  # True is an int to Python, not to this format
    return isinstance(value, tuple(t for t in allowed if t is not None))


def _check(obj: Any, shape: dict[str, dict[str, Any]], where: str) -> list[str]:
    if not isinstance(obj, dict):
        return [f"{where}: expected an object, got {type(obj).__name__}"]
    errors = []
    for name, allowed in shape["required"].items():
        if name not in obj:
            errors.append(f"{where}: missing {name!r}")
        elif not _type_ok(obj[name], allowed):
            errors.append(f"{where}: {name!r} has type {type(obj[name]).__name__}")
    for name, allowed in shape["optional"].items():
        if name in obj and not _type_ok(obj[name], allowed):
            errors.append(f"{where}: {name!r} has type {type(obj[name]).__name__}")
    return errors


def validate_record(record: Any) -> list[str]:
    """What is wrong with one record (an empty list: nothing)."""
    if not isinstance(record, dict) or record.get("kind") not in RECORDS:
        kind = record.get("kind") if isinstance(record, dict) else None
        return [f"record: unknown kind {kind!r}"]
    kind = record["kind"]
    errors = _check(record, RECORDS[kind], kind)
    if errors:
        return errors
    if kind == "header":
        for k, node in enumerate(record["tree"]):
            errors += _check(node, TREE_NODE, f"header.tree[{k}]")
            if isinstance(node, dict) and node.get("kind") not in NODE_KINDS:
                errors.append(f"header.tree[{k}]: kind {node.get('kind')!r}")
    elif kind == "tick":
        if record["status"] not in STATUSES:
            errors.append(f"tick {record['tick']}: status {record['status']!r}")
        for k, visit in enumerate(record.get("nodes", [])):
            errors += _check(visit, VISIT, f"tick {record['tick']}.nodes[{k}]")
            if isinstance(visit, dict) and visit.get("status") not in STATUSES:
                errors.append(f"tick {record['tick']}.nodes[{k}]: status {visit.get('status')!r}")
        if not all(isinstance(i, int) and not isinstance(i, bool) for i in record.get("visited", [])):
            errors.append(f"tick {record['tick']}.visited: expected node ids")
        for k, change in enumerate(record.get("changes", [])):
            if not (isinstance(change, list) and len(change) == 4 and isinstance(change[0], int)
                    and change[1] in STATUSES and isinstance(change[2], str) and isinstance(change[3], int)):
                errors.append(f"tick {record['tick']}.changes[{k}]: expected [id, status, feedback, end_us], "
                              f"got {change!r}")
        for k, entry in enumerate(record.get("blackboard", [])):
            errors += _check(entry, BLACKBOARD_ENTRY, f"tick {record['tick']}.blackboard[{k}]")
            if isinstance(entry, dict) and entry.get("op") not in BLACKBOARD_OPS:
                errors.append(f"tick {record['tick']}.blackboard[{k}]: op {entry.get('op')!r}")
        for k, art in enumerate(record.get("artifacts", [])):
            errors += _check(art, ARTIFACT, f"tick {record['tick']}.artifacts[{k}]")
            if isinstance(art, dict) and not ("path" in art or "error" in art):
                errors.append(f"tick {record['tick']}.artifacts[{k}]: neither path nor error")
        for k, item in enumerate(record.get("stopped", [])):
            if not (isinstance(item, list) and len(item) == 2 and isinstance(item[0], int) and item[1] in STATUSES):
                errors.append(f"tick {record['tick']}.stopped[{k}]: expected [id, status], got {item!r}")
        if not all(isinstance(i, int) for i in record.get("started", [])):
            errors.append(f"tick {record['tick']}.started: expected node ids")
    elif kind == "event":
        for name in EVENT_TYPES.get(record["type"], ()):
            if name not in record:
                errors.append(f"event {record['type']} (tick {record['tick']}): missing {name!r}")
        if record["type"] == "hal" and not ("result" in record or "error" in record):
            errors.append(f"event hal (tick {record['tick']}): neither result nor error")
    return errors


def validate_trace(records: Iterable[dict[str, Any]]) -> list[str]:
    """Every record's shape, and their order (see the module docstring)."""
    records = list(records)
    if not records:
        return ["trace: empty"]
    errors = []
    if records[0].get("kind") != "header":
        errors.append("trace: the first record is not the header")
    ids: set[int] = set()
    last_tick = 0
    for k, record in enumerate(records):
        errors += validate_record(record)
        kind = record.get("kind")
        if kind == "header":
            if k != 0:
                errors.append(f"record {k}: a second header")
            ids = {n.get("id") for n in record.get("tree", []) if isinstance(n, dict)}
            if ids != set(range(len(ids))):
                errors.append("header: node ids are not 0..N-1")
        elif kind == "tick":
            if record.get("tick") != last_tick + 1:
                errors.append(f"record {k}: tick {record.get('tick')} after tick {last_tick}")
            last_tick = record.get("tick", last_tick)
            seen = [v.get("id") for v in record.get("nodes", []) if isinstance(v, dict)]
            seen += list(record.get("visited", [])) + [c[0] for c in record.get("changes", []) if isinstance(c, list) and c]
            for i in seen:
                if i not in ids:
                    errors.append(f"tick {last_tick}: node id {i} is not in the tree")
        elif kind == "event":
            if not 1 <= record.get("tick", 0) <= last_tick + 1:
                errors.append(f"record {k}: event of tick {record.get('tick')} after tick {last_tick}")
        elif kind == "end" and k != len(records) - 1:
            errors.append(f"record {k}: records after the end record")
    return errors
