"""`pickfirst trace show|stats|html|export` on a real (small) sim run, the replay's
navigation as pure functions, and the interactive mode on a pseudo-terminal."""
import fcntl
import json
import os
import re
import select
import struct
import subprocess
import sys
import termios
import time

from conftest_trace import small_run  # noqa: F401  (fixture)
from executive.trace.model import (load_trace, matching_nodes, next_failure, prev_failure, read_trace, step,
                                   visible_nodes)
from executive.trace.schema import validate_trace
from executive.trace.show import ShowState, handle_key, parse_keys, render_tick

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def cli(*args, timeout=120):
    proc = subprocess.run([sys.executable, "-m", "executive.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)
    return proc


def test_a_run_writes_a_valid_trace_with_hal_calls_and_artifacts(small_run):
    records = read_trace(small_run / "trace.jsonl")
    assert validate_trace(records) == []
    trace = load_trace(small_run)
    summary = json.loads((small_run / "summary.json").read_text())
    assert trace.complete and trace.end["status"] == summary["status"] and summary["html"].endswith("trace.html")
    hal = [e for e in trace.events if e["type"] == "hal"]
    assert {"arm", "suction", "tote_cam_0", "recognition_cam"} <= {e["device"] for e in hal}
    assert all(e["duration_s"] >= 0 and ("result" in e or "error" in e) for e in hal)
    assert not any(e["role"] == "ground_truth" for e in hal)
    arts = [a for t in trace.ticks for a in t.artifacts]
    affordance = [a for a in arts if a["kind"] == "affordance"]
    crops = [a for a in arts if a["kind"] == "recognition"]
    perceived = [t for t in trace.ticks if any(b["key"] == "/task/heightmap" for b in t.blackboard)]
    assert len(affordance) == len(perceived) >= summary["objects_total"]
    seen = [e["views_seen"] for e in trace.events if e["type"] == "recognition"]
    assert len(seen) == summary["recognitions"] and len(crops) == sum(seen)  # one crop per camera that saw it
    for a in arts:
        assert "error" not in a and (small_run / a["path"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    keys = {b["key"] for t in trace.ticks for b in t.blackboard}
    assert {"/task/heightmap", "/task/proposals", "/task/decision", "/task/recognition"} <= keys


def test_show_prints_the_tree_at_a_tick_as_plain_text_when_piped(small_run):
    trace = load_trace(small_run)
    # the first tick that drew the affordance map (its events and artifact are shown too)
    tick = next(t for t in trace.ticks if t.events and any(a["kind"] == "affordance" for a in t.artifacts))
    proc = cli("trace", "show", small_run, "--tick", tick.tick)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert not ANSI.search(out)  # piped: no colour codes
    assert out.startswith(f"tick {tick.tick} of {trace.ticks[-1].tick}")
    for visit in tick.visits.values():
        name = trace.nodes[visit.id].name
        symbol = {"SUCCESS": "✔", "FAILURE": "✕", "RUNNING": "*", "INVALID": "-"}[visit.status]
        line = next(l for l in out.splitlines() if f" {name} " in l + " ")
        assert symbol in line and visit.feedback in line
    assert "├── " in out and "└── " in out and "events:" in out and "artifact affordance:" in out

    every = cli("trace", "show", small_run).stdout  # no --tick: every tick, in order
    assert [int(m) for m in re.findall(r"^tick (\d+) of", every, re.M)] == [t.tick for t in trace.ticks]


def test_show_filters_by_node_name_and_jumps_to_failures(small_run):
    trace = load_trace(small_run)
    out = cli("trace", "show", small_run, "--tick", 1, "--filter", "pick with primitive").stdout
    tree = [l for l in out.splitlines() if re.search(r"(\[o\]|\{o\}|\{-\}|\[-\]|-->|-\^-) ", l)]
    assert len(tree) == 1 + len(trace.ancestors(matching_nodes(trace, "pick with primitive")[0]))
    assert "pick with primitive" in tree[-1] and not any("capture source" in l for l in tree)
    failures = cli("trace", "show", small_run, "--failures").stdout
    shown = [int(m) for m in re.findall(r"^tick (\d+) of", failures, re.M)]
    assert shown == [t.tick for t in trace.ticks if t.failed()] and shown
    assert cli("trace", "show", small_run, "--filter", "no such node").returncode == 1
    missing = cli("trace", "show", small_run.parent / "nope")
    assert missing.returncode == 2 and "no trace at" in missing.stderr


def test_stats_count_what_the_run_summary_counts(small_run):
    proc = cli("trace", "stats", small_run, "--json")
    assert proc.returncode == 0, proc.stderr
    stats = json.loads(proc.stdout)
    summary = json.loads((small_run / "summary.json").read_text())
    assert {p: s["attempts"] for p, s in stats["primitives"].items()} == summary["attempts"]
    assert {p: s["successes"] for p, s in stats["primitives"].items() if s["successes"]} == summary["successes"]
    trace = load_trace(small_run)
    by_name = {n["name"]: n for n in stats["nodes"]}
    assert by_name["stow"]["ticks"] == len(trace.ticks)
    place = by_name["place"]
    assert place["success"] == summary["placed"] and place["max_s"] >= place["mean_s"] > 0
    assert stats["hal"]["arm.move_to"]["calls"] == sum(1 for e in trace.events
                                                       if e["type"] == "hal" and e["operation"] == "move_to"
                                                       and e["device"] == "arm")
    text = cli("trace", "stats", small_run).stdout
    assert "primitives" in text and "pick with primitive" in text and "arm.move_to" in text


def test_html_is_one_self_contained_file(small_run, tmp_path):
    out = tmp_path / "elsewhere" / "view.html"
    proc = cli("trace", "html", small_run, "-o", out)
    assert proc.returncode == 0, proc.stderr
    page = out.read_text(encoding="utf-8")
    assert "<script src" not in page and "<link rel=\"stylesheet\"" not in page
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page)  # nothing fetched from anywhere
    pngs = page.count("data:image/png;base64,")
    arts = sum(len(t.artifacts) for t in load_trace(small_run).ticks)
    assert pngs == arts > 0
    assert (small_run / "trace.html").exists()  # written by the run (--html)


def test_chrome_trace_export_is_valid_trace_event_json(small_run, tmp_path):
    out = tmp_path / "run.trace.json"
    assert cli("trace", "export", small_run, "--format", "chrome", "-o", out).returncode == 0
    data = json.loads(out.read_text())
    events = data["traceEvents"]
    assert isinstance(events, list) and data["displayTimeUnit"] == "ms"
    for e in events:
        assert e["ph"] in ("X", "i", "M") and isinstance(e["pid"], int) and isinstance(e["tid"], int)
        assert isinstance(e["name"], str)
        if e["ph"] != "M":
            assert isinstance(e["ts"], int) and e["ts"] >= 0  # whole microseconds
        if e["ph"] == "X":
            assert e["dur"] >= 0
        if e["ph"] == "i":
            assert e["s"] in ("t", "p", "g")
    trace = load_trace(small_run)
    tree = [e for e in events if e["ph"] == "X" and e["tid"] == 1]
    assert len(tree) == len(trace.ticks) + sum(len(t.visits) for t in trace.ticks)
    # complete events on one thread must nest (no partial overlap) for the viewers to stack them
    stack = []
    for e in sorted(tree, key=lambda e: (e["ts"], -e["dur"])):
        end = e["ts"] + e["dur"]
        while stack and stack[-1] <= e["ts"]:
            stack.pop()
        assert not stack or end <= stack[-1], e
        stack.append(end)
    hal = [e for e in events if e["ph"] == "X" and e["tid"] == 2]
    assert len(hal) == sum(1 for e in trace.events if e["type"] == "hal")
    names = {e["args"]["name"] for e in events if e["ph"] == "M" and e["name"] == "thread_name"}
    assert names == {"tree", "HAL", "events"}


def test_py_trees_js_export_has_a_snapshot_per_tick(small_run):
    proc = cli("trace", "export", small_run, "--format", "py_trees_js")
    snapshots = json.loads(proc.stdout)
    trace = load_trace(small_run)
    assert len(snapshots) == len(trace.ticks)
    for snap, tick in zip(snapshots, trace.ticks):
        behaviours = snap["behaviours"]
        assert set(behaviours) == {str(n.id) for n in trace.nodes}
        for b in behaviours.values():
            assert {"id", "status", "name", "colour", "children", "data"} <= set(b)
            assert b["status"] in ("SUCCESS", "FAILURE", "RUNNING", "INVALID")
            assert all(c in behaviours for c in b["children"]) and re.fullmatch(r"#[0-9A-F]{6}", b["colour"])
        assert snap["visited_path"] == [str(i) for i in tick.visits]
        assert isinstance(snap["timestamp"], float) and isinstance(snap["blackboard"]["data"], dict)


# -- navigation -----------------------------------------------------------------------------

def test_navigation_steps_jumps_and_filters(small_run):
    trace = load_trace(small_run)
    last = len(trace.ticks) - 1
    assert step(trace, 0, -1) == 0 and step(trace, 0, 1) == 1 and step(trace, last, 5) == last
    fails = [t.index for t in trace.ticks if t.failed()]
    assert fails, "the small run has failed ticks (the source found empty at the end at least)"
    assert next_failure(trace, -1) == fails[0] and prev_failure(trace, fails[0]) in (None, *fails)
    assert next_failure(trace, fails[-1]) is None
    pick = matching_nodes(trace, "PICK with")
    assert [trace.nodes[i].name for i in pick] == ["pick with primitive"]
    assert visible_nodes(trace, "pick with primitive") == {*pick, *trace.ancestors(pick[0])}

    s = ShowState()
    for key, index in (("n", 1), ("RIGHT", 2), ("p", 1), ("LEFT", 0), ("LEFT", 0), ("G", last), ("g", 0)):
        s = handle_key(trace, s, key)
        assert s.index == index, key
    s = handle_key(trace, s, "f")
    assert s.index == fails[0]
    for ch in "/pick with primitive":
        s = handle_key(trace, s, ch)
    assert s.prompt == "/" and s.typed == "pick with primitive" and s.pattern == ""
    s = handle_key(trace, s, "ENTER")
    assert s.pattern == "pick with primitive" and s.prompt is None
    tree = [l for l in render_tick(trace, s.index, pattern=s.pattern) if "--> " in l]
    assert [l.split("--> ")[1].split(" ")[0] for l in tree] == ["pick"]  # only the match, with its ancestors
    s = handle_key(trace, s, "c")
    assert s.pattern == ""
    for key in (":", "2", "ENTER"):
        s = handle_key(trace, s, key)
    assert trace.ticks[s.index].tick == 2
    for key in (":", "9", "9", "9", "ENTER"):
        s = handle_key(trace, s, key)
    assert trace.ticks[s.index].tick == 2 and "no tick 999" in s.message
    s = handle_key(trace, handle_key(trace, s, "/"), "ESC")
    assert s.prompt is None
    assert handle_key(trace, s, "q").quit


def test_terminal_keys_are_parsed():
    assert parse_keys(b"n\x1b[C\x1b[Dq") == ["n", "RIGHT", "LEFT", "q"]
    assert parse_keys(b"\x1b\r\x7f\x1b[5~") == ["ESC", "ENTER", "BACKSPACE", "PGUP"]


def _read_until(fd, pattern, timeout=60.0):
    data = b""
    deadline = time.monotonic() + timeout
    while pattern.encode() not in ANSI.sub("", data.decode(errors="ignore")).encode():
        left = deadline - time.monotonic()
        if left <= 0:
            raise AssertionError(f"no {pattern!r} on the terminal; got {data[-600:]!r}")
        ready, _, _ = select.select([fd], [], [], left)
        if ready:
            try:
                chunk = os.read(fd, 65536)
            except OSError:
                break
            if not chunk:
                break
            data += chunk
    return ANSI.sub("", data.decode(errors="ignore"))


def test_interactive_replay_on_a_terminal(small_run):
    trace = load_trace(small_run)
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 60, 140, 0, 0))
    env = dict(os.environ, TERM="xterm", COLUMNS="140", LINES="60")
    proc = subprocess.Popen([sys.executable, "-m", "executive.cli", "trace", "show", str(small_run)],
                            stdin=slave, stdout=slave, stderr=slave, env=env, close_fds=True)
    os.close(slave)
    try:
        last = trace.ticks[-1].tick
        screen = _read_until(master, "q quit")  # the help line ends the first screen
        assert f"tick 1 of {last}" in screen and "[o] stow" in screen
        os.write(master, b"n")
        _read_until(master, f"tick 2 of {last}")
        os.write(master, b"G")
        _read_until(master, f"tick {last} of {last}")
        os.write(master, b"/recognize\r")
        screen = _read_until(master, "filter: recognize")
        os.write(master, b"q")
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)


def test_show_groups_ticks_by_attempt(small_run):
    trace = load_trace(small_run)
    attempts = sorted({t.attempt for t in trace.ticks if t.attempt})
    assert attempts[:2] == [1, 2]  # many ticks per attempt, numbered by the tree's cycles
    out = cli("trace", "show", small_run, "--attempt", 2).stdout
    shown = [int(m) for m in re.findall(r"^tick (\d+) of \d+  attempt 2", out, re.M)]
    assert shown == [t.tick for t in trace.ticks if t.attempt == 2] and len(shown) > 1
    assert cli("trace", "show", small_run, "--attempt", 999).returncode == 1
