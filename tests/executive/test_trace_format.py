"""The trace format pickfirst.trace/2: what the recorder writes is what the docs and the
schema say, reads back to the same tree states, and survives a crash mid-write; /1 traces
still open."""
import json
import re
from pathlib import Path

import numpy as np
import py_trees
import pytest
from py_trees.common import Access, Status

from executive.trace import FORMAT, TraceRecorder, read_trace, summarise
from executive.trace.model import load_trace, next_failure
from executive.trace.schema import EVENT_TYPES, RECORDS, TICK, TREE_NODE, VISIT, validate_trace
from executive.trace.show import render_tick
from executive.trace.stats import compute_stats

ROOT = Path(__file__).resolve().parents[2]


class Step(py_trees.behaviour.Behaviour):
    """Returns the statuses of `script` in turn (the last one for ever), writes the tick count."""

    def __init__(self, name, script, key=None):
        super().__init__(name)
        self.script = list(script)
        self.n = 0
        self.key = key
        if key:
            self.bb = self.attach_blackboard_client(name=name, namespace="/task")
            self.bb.register_key(key=key, access=Access.WRITE)

    def update(self):
        status = self.script[min(self.n, len(self.script) - 1)]
        self.n += 1
        self.feedback_message = f"{self.name} call {self.n}"
        if self.key:
            setattr(self.bb, self.key, {"n": self.n, "image": np.zeros((40, 30, 3), np.uint8)})
        return status


def small_tree():
    S, F, R = Status.SUCCESS, Status.FAILURE, Status.RUNNING
    work = py_trees.composites.Sequence("work", memory=True, children=[
        Step("fetch", [S, S, S, S], key="fetched"),
        Step("long action", [R, S, R, F, S]),
    ])
    return py_trees.composites.Selector("root", memory=False, children=[Step("done?", [F, F, F, F, S]), work])


def record(tmp_path, ticks=5, close=True):
    """Tick the small tree with a recorder; returns the path and what py_trees said live."""
    py_trees.blackboard.Blackboard.storage.pop("/task/fetched", None)
    tree = py_trees.trees.BehaviourTree(small_tree())
    path = tmp_path / "trace.jsonl"
    recorder = TraceRecorder(path, tree, {"run_id": "t", "task": {"kind": "test"}}, artifacts=None)
    live = []
    tree.add_post_tick_handler(lambda t: live.append(
        {n.name: (n.status.name, n.feedback_message) for n in t.root.iterate()}))
    tree.add_pre_tick_handler(lambda t: recorder.event(  # an event during each tick
        "decision", considered=10 + t.count, suppressed=t.count, alternatives=[{"score": 0.5}],
        big=np.ones((100, 100))))
    for _ in range(ticks):
        tree.tick()
    if close:
        recorder.close("finished: test")
    return path, live, recorder


def test_records_match_the_schema_and_read_back_to_the_live_tree(tmp_path):
    path, live, _ = record(tmp_path)
    records = read_trace(path)
    assert validate_trace(records) == []
    header, ticks = records[0], [r for r in records if r["kind"] == "tick"]
    assert header["format"] == FORMAT == "pickfirst.trace/2"
    assert [n["name"] for n in header["tree"]] == ["root", "done?", "work", "fetch", "long action"]
    assert header["tree"][2] == {"id": 2, "name": "work", "class": "Sequence", "kind": "sequence", "memory": True,
                                 "parent": 0, "children": [3, 4]}
    assert header["task"] == {"kind": "test"} and header["run_id"] == "t"
    assert records[-1]["kind"] == "end" and records[-1]["status"] == "finished: test" and records[-1]["ticks"] == 5
    assert [t["tick"] for t in ticks] == [1, 2, 3, 4, 5]

    trace = load_trace(path)
    names = {n.id: n.name for n in trace.nodes}
    for tick, seen in zip(trace.ticks, live):
        for visit in tick.visits.values():  # every visited node as py_trees had it after the tick
            assert (visit.status, visit.feedback) == seen[names[visit.id]]
        assert tick.status == seen["root"][0]
    # tick 1: "long action" started RUNNING; tick 2 it succeeded: stopped; tick 5: the root succeeded
    assert trace.ticks[0].started == [4, 2, 0]
    assert (4, "SUCCESS") in trace.ticks[1].stopped and (0, "SUCCESS") in trace.ticks[1].stopped
    assert trace.ticks[3].status == "FAILURE" and next_failure(trace, 0) == 3
    # a memory sequence resuming a RUNNING child does not tick the children before it again
    assert 3 not in trace.ticks[3].visits and 4 in trace.ticks[3].visits


def test_a_tick_records_only_what_changed(tmp_path):
    path, live, _ = record(tmp_path)
    records = read_trace(path)
    names = [n["name"] for n in records[0]["tree"]]
    ticks = [r for r in records if r["kind"] == "tick"]
    assert all("nodes" not in t for t in ticks) and "visited" in ticks[0]
    last: dict[int, tuple] = {}
    visited: list[int] = []
    for rec, seen in zip(ticks, live):
        visited = rec.get("visited", visited)  # absent: the same nodes as the tick before
        expected = {i for i in visited if last.get(i) != tuple(seen[names[i]])}
        assert {c[0] for c in rec.get("changes", [])} == expected, rec["tick"]
        assert all(isinstance(c[3], int) for c in rec.get("changes", []))  # when the changed node returned
        for i in visited:
            last[i] = tuple(seen[names[i]])


def test_visits_carry_timing_that_nests(tmp_path):
    path, _, _ = record(tmp_path)
    trace = load_trace(path)
    for tick in trace.ticks:
        for v in tick.visits.values():
            assert 0 <= v.start_us <= v.end_us <= tick.duration_s * 1e6 + 1
            parent = trace.nodes[v.id].parent
            if parent is not None and parent in tick.visits:  # a child runs within its parent
                p = tick.visits[parent]
                assert p.start_us <= v.start_us and v.end_us <= p.end_us


def test_blackboard_writes_are_summarised_never_dumped(tmp_path):
    path, _, _ = record(tmp_path, ticks=3)
    trace = load_trace(path)
    entry = trace.ticks[0].blackboard[0]
    assert entry["key"] == "/task/fetched" and entry["by"] == "fetch" and entry["op"] == "init"
    assert entry["value"] == {"n": 1, "image": {"array": [40, 30, 3], "dtype": "uint8"}}
    assert trace.ticks[1].blackboard == []  # tick 2 resumed "long action": "fetch" was not ticked
    assert trace.ticks[2].blackboard[0]["op"] == "write" and trace.ticks[2].blackboard[0]["value"]["n"] == 2
    assert trace.blackboard_at(1)["/task/fetched"]["tick"] == 1
    assert trace.blackboard_at(2)["/task/fetched"]["value"]["n"] == 2
    event = trace.ticks[0].events[0]
    assert event["big"] == {"array": [100, 100], "dtype": "float64"} and event["considered"] == 10
    assert len(path.read_text()) < 20_000  # a 100 x 100 array would be far more


def test_summaries_of_values():
    from dataclasses import dataclass

    @dataclass
    class Thing:
        name: str
        pose: np.ndarray

    assert summarise(np.float32(0.5)) == 0.5
    assert summarise(np.arange(3)) == [0, 1, 2]
    assert summarise(np.zeros((480, 640))) == {"array": [480, 640], "dtype": "float64"}
    assert summarise(list(range(100))) == {"list": 100, "head": [0, 1, 2]}
    assert summarise(Thing("a", np.eye(4))) == {"_class": "Thing", "name": "a", "pose": {"array": [4, 4], "dtype": "float64"}}
    assert summarise(float("nan")) == "nan" and summarise(Status.RUNNING) == "RUNNING"
    assert len(summarise("x" * 1000)) < 210
    json.dumps(summarise({"deep": [[[[[[1]]]]]], "obj": object()}))  # always JSON-safe


@pytest.mark.parametrize("cut", ["mid_last_line", "mid_middle_line", "after_newline", "header_only"])
def test_a_truncated_trace_still_loads(tmp_path, cut):
    path, _, _ = record(tmp_path)
    data = path.read_bytes()
    lines = data.splitlines(keepends=True)
    if cut == "mid_last_line":
        data = b"".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2]
        whole = len(lines) - 1
    elif cut == "mid_middle_line":
        data = b"".join(lines[:4]) + lines[4][:17]
        whole = 4
    elif cut == "after_newline":
        data = b"".join(lines[:6])
        whole = 6
    else:
        data = lines[0] + lines[1][:5]
        whole = 1
    torn = tmp_path / "torn" / "trace.jsonl"
    torn.parent.mkdir()
    torn.write_bytes(data)
    records = read_trace(torn)
    assert records == [json.loads(line) for line in lines[:whole]]
    trace = load_trace(torn.parent)
    assert not trace.complete and "no end record" in trace.end_status()
    assert trace.torn == (cut != "after_newline")
    assert validate_trace(records) == []
    compute_stats(trace)  # the readers work on what is there
    for k in range(len(trace.ticks)):
        render_tick(trace, k)
    from executive.trace.html import render_html
    assert "trace-data" in render_html(trace)


def test_lines_are_on_disk_after_each_tick_without_close(tmp_path):
    """A run that dies leaves every tick written so far: each line is flushed as written."""
    path, _, recorder = record(tmp_path, ticks=3, close=False)
    try:
        records = read_trace(path)
        assert [r["tick"] for r in records if r["kind"] == "tick"] == [1, 2, 3]
        assert load_trace(path).pending_events == []
        recorder.event("fault", node="x", device="arm", operation="move_to", error="DeviceFault", detail="gone")
        trace = load_trace(path)  # the event of the tick that never finished
        assert [e["type"] for e in trace.pending_events] == ["fault"]
    finally:
        recorder.close()


def test_old_traces_without_timing_still_load(tmp_path):
    """The first recorder's traces (format /1): no t_start, no end_us, no end record."""
    lines = [
        {"kind": "header", "format": "pickfirst.trace/1", "started_utc": "2026-01-01T00:00:00+00:00", "started_monotonic": 10.0,
         "versions": {}, "tree": [{"id": 0, "name": "r", "class": "Selector", "kind": "selector", "memory": False,
                                   "parent": None, "children": [1]},
                                  {"id": 1, "name": "a", "class": "A", "kind": "behaviour", "memory": None,
                                   "parent": 0, "children": []}]},
        {"kind": "event", "tick": 1, "type": "attempt", "t": 10.5, "primitive": "suction-down", "success": False,
         "reason": "no seal"},
        {"kind": "tick", "tick": 1, "t": 11.0, "clock": None, "duration_s": 1.0, "status": "FAILURE",
         "nodes": [{"id": 1, "status": "FAILURE", "feedback": "no"}, {"id": 0, "status": "FAILURE", "feedback": ""}]},
    ]
    path = tmp_path / "trace.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in lines))
    assert validate_trace(read_trace(path)) == []
    trace = load_trace(path)
    assert trace.ticks[0].visits[1].duration_s is None and trace.ticks[0].start == 10.0
    stats = compute_stats(trace)
    assert stats["primitives"]["suction-down"]["failures"] == 1 and stats["nodes"][1]["mean_s"] is None
    assert "✕" in "\n".join(render_tick(trace, 0))


def test_the_docs_describe_every_field_of_the_schema():
    doc = (ROOT / "docs" / "trace-format.md").read_text(encoding="utf-8")
    documented = set(re.findall(r"`([a-z_]+)`", doc))
    fields = set()
    for shape in (*RECORDS.values(), TREE_NODE, TICK, VISIT):
        fields |= set(shape["required"]) | set(shape["optional"])
    for names in EVENT_TYPES.values():
        fields |= set(names)
    fields |= set(EVENT_TYPES)
    missing = sorted(fields - documented)
    assert not missing, f"docs/trace-format.md does not mention: {missing}"
    assert "python -m bench.trace_overhead" in doc


def test_a_failed_alternative_before_a_successful_one_is_a_failure_to_jump_to(tmp_path):
    tree = [{"id": 0, "name": "r", "class": "Selector", "kind": "selector", "memory": False, "parent": None,
             "children": [1]},
            {"id": 1, "name": "pick", "class": "Pick", "kind": "behaviour", "memory": None, "parent": 0, "children": []}]
    lines = [
        {"kind": "header", "format": FORMAT, "started_utc": "2026-01-01T00:00:00+00:00", "started_monotonic": 10.0,
         "versions": {}, "tree": tree},
        {"kind": "tick", "tick": 1, "attempt": 1, "t": 10.1, "clock": 0.05, "duration_s": 0.01, "status": "RUNNING",
         "visited": [1, 0], "changes": [[1, "RUNNING", "", 5], [0, "RUNNING", "", 9]], "end_us": [5, 9]},
        {"kind": "event", "tick": 2, "type": "attempt", "t": 10.15, "primitive": "grasp-down", "success": False,
         "reason": "closed on nothing"},
        {"kind": "event", "tick": 2, "type": "attempt", "t": 10.18, "primitive": "suction-down", "success": True,
         "reason": "sealed"},
        {"kind": "tick", "tick": 2, "attempt": 1, "t": 10.2, "clock": 0.1, "duration_s": 0.01, "status": "RUNNING",
         "end_us": [4, 8]},
    ]
    path = tmp_path / "trace.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in lines))
    assert validate_trace(read_trace(path)) == []
    trace = load_trace(path)
    assert trace.ticks[1].visits[1].status == "RUNNING" and trace.ticks[1].visits[1].end_us == 4  # replayed
    assert trace.ticks[1].attempt == 1 and trace.ticks[1].status == "RUNNING"
    assert not trace.ticks[0].failed() and trace.ticks[1].failed() and next_failure(trace, 0) == 1


def test_a_corrupt_line_in_the_middle_is_skipped_and_named_not_called_a_torn_end(tmp_path):
    path, _, _ = record(tmp_path)
    lines = path.read_bytes().splitlines(keepends=True)
    lines[3] = b'{"kind": "tick", "tick": \xff garbage\n'  # line 4 of the file
    path.write_bytes(b"".join(lines))
    trace = load_trace(path)
    assert trace.corrupt_lines == [4] and not trace.torn
    assert len(read_trace(path)) == len(lines) - 1  # everything after the bad line is read
    assert trace.end is not None and "1 corrupt line skipped (line 4)" in trace.end_status()
    assert "torn" not in trace.end_status()
