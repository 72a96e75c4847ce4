"""`pickfirst trace show`: the tree at a tick as a colour-coded unicode tree.

Plain text when stdout is not a terminal (or with `--plain`): the selected ticks, one
after another. On a terminal, an interactive replay: n/p (or the arrow keys) step,
f/F jump to the next/previous failure, / filters by node name, : jumps to a tick,
h lists the tick's HAL calls, q quits. The key handling (`handle_key`) and the drawing
(`render_tick`) are pure functions of the trace and a `ShowState`; only
`interactive()` touches the terminal.
"""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
from dataclasses import dataclass
from typing import Any, Iterable, TextIO

from executive.trace.model import (
    Tick,
    Trace,
    matching_nodes,
    next_failure,
    prev_failure,
    relative_time,
    step,
    visible_nodes,
)

SYMBOL = {"SUCCESS": "✔", "FAILURE": "✕", "RUNNING": "*", "INVALID": "-", None: "·"}
ANSI = {"SUCCESS": "\x1b[32m", "FAILURE": "\x1b[31m", "RUNNING": "\x1b[34m", "INVALID": "\x1b[33m",
        None: "\x1b[2m", "dim": "\x1b[2m", "bold": "\x1b[1m", "cyan": "\x1b[36m", "reset": "\x1b[0m",
        "reverse": "\x1b[7m"}
HELP = "n/→ next  p/← prev  f/F next/prev failure  g/G first/last  / filter  : tick  h HAL calls  ↑/↓ scroll  q quit"


def marker(kind: str, memory: bool | None) -> str:
    if kind == "selector":
        return "{o}" if memory else "[o]"
    if kind == "sequence":
        return "{-}" if memory else "[-]"
    if kind == "parallel":
        return "/_/"
    if kind == "decorator":
        return "-^-"
    return "-->"


class _Paint:
    def __init__(self, color: bool) -> None:
        self.color = color

    def __call__(self, text: str, style: Any) -> str:
        if not self.color or not text:
            return text
        return f"{ANSI[style]}{text}{ANSI['reset']}"


def _ms(seconds: float | None) -> str:
    if seconds is None:
        return ""
    if seconds >= 1.0:
        return f"{seconds:.2f} s"
    return f"{seconds * 1000:.1f} ms"


def compact(value: Any, limit: int = 100) -> str:
    """A value summary on one line, cut at `limit` characters."""
    text = value if isinstance(value, str) else json.dumps(value, separators=(",", ":"), ensure_ascii=False)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def brief(value: Any) -> str:
    """A value summary (see `executive.trace.summarise`) as short readable text:
    `uint8[480×640×3]`, `[123 items: ...]`, `Heightmap(resolution=0.002, ...)`."""
    if isinstance(value, dict):
        if set(value) == {"array", "dtype"}:
            return f"{value['dtype']}[{'×'.join(str(d) for d in value['array'])}]"
        if set(value) == {"list", "head"}:
            head = ", ".join(brief(v) for v in value["head"][:1])
            return f"[{value['list']} items: {head}, …]"
        if "_class" in value:
            fields = ", ".join(f"{k}={brief(v)}" for k, v in value.items() if k not in ("_class", "repr"))
            return f"{value['_class']}({fields or value.get('repr', '')})"
        return "{" + ", ".join(f"{k}: {brief(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(brief(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:.5g}"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    return json.dumps(value)


def _position(p: Any) -> str:
    if isinstance(p, list) and all(isinstance(v, (int, float)) for v in p):
        return "(" + ", ".join(f"{v:.3f}" for v in p) + ")"
    return compact(p, 40)


def describe_event(e: dict[str, Any]) -> str:
    """One line for an event record."""
    kind = e.get("type")
    if kind == "decision":
        alts = e.get("alternatives") or []
        best = ", ".join(f"{a.get('primitive')} {a.get('score')}" for a in alts[:3] if isinstance(a, dict))
        return (f"decision: {len(alts)} alternatives of {e.get('considered')} "
                f"({e.get('suppressed')} suppressed){': ' + best if best else ''}")
    if kind == "attempt":
        mark = "✔" if e.get("success") else "✕"
        return (f"attempt {mark} {e.get('primitive')} {e.get('reason')}, score {e.get('score')}, "
                f"{e.get('vacuum_kpa')} kPa at {_position(e.get('position'))}")
    if kind == "rejected":
        return f"rejected: {e.get('primitive')} {e.get('reason')}"
    if kind == "recognition":
        truth = f", truth {e.get('truth')}" if "truth" in e else ""
        return (f"recognition: {e.get('name')} ({e.get('confidence')}), measured {e.get('measured_kg')} kg, "
                f"{e.get('views_seen')} views{truth}")
    if kind == "place":
        ok = "confirmed" if e.get("confirmed") else "NOT confirmed by the scale"
        return f"place: {e.get('name') or 'unknown'} -> {e.get('bin')}, gained {e.get('gained_kg')} kg, {ok}"
    if kind == "fault":
        return f"fault: {e.get('node')}: {e.get('device')}.{e.get('operation')} {e.get('error')}: {e.get('detail')}"
    if kind == "hal":
        args = ", ".join(brief(a) for a in e.get("args") or []) if isinstance(e.get("args"), list) else ""
        head = f"hal: {e.get('device')}.{e.get('operation')}({compact(args, 60)}) {_ms(e.get('duration_s'))}"
        if e.get("error"):
            return f"{head} -> {e.get('error')}: {e.get('detail')}"
        return f"{head} -> {compact(brief(e.get('result')), 80)}"
    rest = {k: v for k, v in e.items() if k not in ("kind", "tick", "type", "t")}
    return f"{kind}: {compact(rest, 120)}"


@dataclass(frozen=True)
class ShowState:
    index: int = 0  # which tick (index into trace.ticks)
    pattern: str = ""  # node-name filter
    scroll: int = 0  # first line shown (interactive)
    show_hal: bool = False
    prompt: str | None = None  # "/" or ":" while typing
    typed: str = ""
    message: str = ""
    quit: bool = False


def handle_key(trace: Trace, state: ShowState, key: str) -> ShowState:
    """The state after one key (names: RIGHT, LEFT, UP, DOWN, HOME, END, PGUP, PGDN,
    ENTER, ESC, BACKSPACE, or the character)."""
    r = dataclasses.replace
    if state.prompt is not None:
        if key == "ENTER":
            if state.prompt == "/":
                pattern = state.typed.strip()
                if pattern and not matching_nodes(trace, pattern):
                    return r(state, prompt=None, typed="", message=f"no node matches {pattern!r}")
                return r(state, prompt=None, typed="", pattern=pattern, scroll=0,
                         message=f"filter: {pattern}" if pattern else "filter cleared")
            try:
                index = trace.index_of_tick(int(state.typed))
            except (ValueError, IndexError) as exc:
                return r(state, prompt=None, typed="", message=str(exc) if isinstance(exc, IndexError)
                         else f"not a tick number: {state.typed!r}")
            return r(state, prompt=None, typed="", index=index, scroll=0, message="")
        if key == "ESC":
            return r(state, prompt=None, typed="", message="")
        if key == "BACKSPACE":
            return r(state, typed=state.typed[:-1])
        if len(key) == 1 and key.isprintable():
            return r(state, typed=state.typed + key)
        return state
    nodes = matching_nodes(trace, state.pattern) if state.pattern else None
    if key in ("n", "RIGHT", " ", "l"):
        return r(state, index=step(trace, state.index, 1), scroll=0, message="")
    if key in ("p", "LEFT", "b"):
        return r(state, index=step(trace, state.index, -1), scroll=0, message="")
    if key in ("f", "F"):
        found = (next_failure if key == "f" else prev_failure)(trace, state.index, nodes)
        if found is None:
            where = "after" if key == "f" else "before"
            return r(state, message=f"no failure {where} tick {trace.ticks[state.index].tick}" if trace.ticks else "")
        return r(state, index=found, scroll=0, message="")
    if key in ("g", "HOME"):
        return r(state, index=0, scroll=0, message="")
    if key in ("G", "END"):
        return r(state, index=max(len(trace.ticks) - 1, 0), scroll=0, message="")
    if key in ("/", ":"):
        return r(state, prompt=key, typed="", message="")
    if key == "c":
        return r(state, pattern="", message="filter cleared")
    if key == "h":
        return r(state, show_hal=not state.show_hal)
    if key in ("DOWN", "j"):
        return r(state, scroll=state.scroll + 1)
    if key in ("UP", "k"):
        return r(state, scroll=max(state.scroll - 1, 0))
    if key == "PGDN":
        return r(state, scroll=state.scroll + 10)
    if key == "PGUP":
        return r(state, scroll=max(state.scroll - 10, 0))
    if key in ("q", "Q", "\x04"):
        return r(state, quit=True)
    return state


def tree_lines(trace: Trace, tick: Tick, *, color: bool = False, pattern: str = "") -> list[str]:
    """The tree at `tick`: each node's marker, name, status symbol, feedback and time."""
    paint = _Paint(color)
    visible = visible_nodes(trace, pattern) if pattern else None
    matches = set(matching_nodes(trace, pattern)) if pattern else set()
    lines: list[str] = []

    def walk(node_id: int, prefix: str, branch: str) -> None:
        node = trace.nodes[node_id]
        visit = tick.visits.get(node_id)
        status = visit.status if visit is not None else None
        if visit is None:  # not ticked in this tick
            text = paint(f"{marker(node.kind, node.memory)} {node.name} {SYMBOL[None]}", None)
        else:
            name = paint(node.name, "bold") if node_id in matches else node.name
            text = f"{marker(node.kind, node.memory)} {name} {paint(SYMBOL[status], status)}"
            if visit.feedback:
                text += f" -- {visit.feedback}"
            if visit.duration_s is not None and node.kind == "behaviour":
                text += " " + paint(f"[{_ms(visit.duration_s)}]", "dim")
        lines.append(prefix + branch + text)
        children = [c for c in node.children if visible is None or c in visible]
        child_prefix = prefix + ("" if not branch else ("    " if branch == "└── " else "│   "))
        for k, child in enumerate(children):
            walk(child, child_prefix, "└── " if k == len(children) - 1 else "├── ")

    for root in [n.id for n in trace.nodes if n.parent is None]:
        if visible is None or root in visible:
            walk(root, "", "")
    return lines


def tick_heading(trace: Trace, tick: Tick, color: bool = False) -> str:
    paint = _Paint(color)
    clock = "" if tick.clock is None else f"  clock {tick.clock:.2f} s"
    attempt = "" if tick.attempt is None else paint(f"  attempt {tick.attempt}", "cyan")
    return (paint(f"tick {tick.tick} of {trace.ticks[-1].tick}", "bold") + attempt + "  "
            + paint(f"{SYMBOL[tick.status]} {tick.status}", tick.status)
            + f"  {_ms(tick.duration_s)}  at +{relative_time(trace, tick.start):.3f} s{clock}")


def render_tick(trace: Trace, index: int, *, color: bool = False, pattern: str = "",
                show_hal: bool = False) -> list[str]:
    """Everything about one tick, as lines: heading, tree, lifecycle, blackboard, events, artifacts."""
    paint = _Paint(color)
    tick = trace.ticks[index]
    lines = [tick_heading(trace, tick, color)]
    if pattern:
        lines.append(paint(f"filter: {pattern}", "cyan"))
    lines.extend(tree_lines(trace, tick, color=color, pattern=pattern))
    name = lambda i: trace.nodes[i].name if 0 <= i < len(trace.nodes) else str(i)  # noqa: E731
    if tick.started:
        lines.append("started: " + ", ".join(name(i) for i in tick.started))
    if tick.stopped:
        lines.append("stopped: " + ", ".join(f"{name(i)} ({s})" for i, s in tick.stopped))
    if tick.blackboard:
        lines.append(paint("blackboard written:", "dim"))
        for entry in tick.blackboard:
            value = "(unset)" if entry.get("op") == "unset" else compact(brief(entry.get("value")), 90)
            lines.append(f"  {entry.get('key')} = {value}  " + paint(f"({entry.get('by')})", "dim"))
    hal = [e for e in tick.events if e.get("type") == "hal"]
    other = [e for e in tick.events if e.get("type") != "hal"]
    if other or hal:
        lines.append(paint("events:", "dim"))
    for e in tick.events:
        if e.get("type") == "hal" and not (show_hal or e.get("error")):
            continue
        style = "FAILURE" if e.get("type") == "fault" or e.get("error") or e.get("success") is False else None
        text = "  " + describe_event(e)
        lines.append(paint(text, style) if style and color else text)
    if hal:
        errors = sum(1 for e in hal if e.get("error"))
        total = sum(float(e.get("duration_s") or 0.0) for e in hal)
        lines.append(f"  {len(hal)} HAL calls, {total:.3f} s, {errors} errors" + ("" if show_hal else " (h/--hal: list)"))
    for art in tick.artifacts:
        if art.get("error"):
            lines.append(f"artifact {art.get('kind')}: not drawn ({art['error']})")
        else:
            lines.append(f"artifact {art.get('kind')}: {art.get('path')} -- {art.get('caption', '')}")
    if index == len(trace.ticks) - 1:
        if trace.pending_events:
            lines.append(paint(f"after the last tick, {len(trace.pending_events)} events of an unfinished tick:", "FAILURE"))
            lines.extend("  " + describe_event(e) for e in trace.pending_events[-10:])
        lines.append(paint(f"end: {trace.end_status()}", "dim"))
    return lines


def plain(trace: Trace, indices: Iterable[int], out: TextIO, *, color: bool = False, pattern: str = "",
          show_hal: bool = False) -> None:
    first = True
    for index in indices:
        if not first:
            out.write("\n")
        first = False
        out.write("\n".join(render_tick(trace, index, color=color, pattern=pattern, show_hal=show_hal)) + "\n")


def screen(trace: Trace, state: ShowState, rows: int, cols: int, color: bool = True) -> str:
    """The interactive screen for `state` on a `rows` x `cols` terminal."""
    body = render_tick(trace, state.index, color=color, pattern=state.pattern, show_hal=state.show_hal)
    room = max(rows - 2, 1)
    scroll = min(state.scroll, max(len(body) - room, 0))
    shown = body[scroll: scroll + room]
    more = len(body) - scroll - len(shown)
    if state.prompt is not None:
        footer = ("filter nodes: " if state.prompt == "/" else "go to tick: ") + state.typed + "▏"
    else:
        footer = state.message or HELP
    if more > 0:
        footer = f"[{more} more lines ↓] " + footer
    paint = _Paint(color)
    lines = [_clip(line, cols) for line in shown]
    lines += [""] * (room - len(lines))
    return "\x1b[H\x1b[2J" + "\r\n".join(lines) + "\r\n" + paint(_clip(footer, cols), "reverse")


def _clip(line: str, cols: int) -> str:
    """Cut a line to `cols` visible characters (ANSI colour codes take no room)."""
    out, seen, k = [], 0, 0
    while k < len(line):
        if line[k] == "\x1b":
            end = line.find("m", k)
            if end < 0:
                break
            out.append(line[k:end + 1])
            k = end + 1
            continue
        if seen >= cols:
            break
        out.append(line[k])
        seen += 1
        k += 1
    text = "".join(out)
    return text + ANSI["reset"] if "\x1b" in text else text


_ESCAPES = {"\x1b[C": "RIGHT", "\x1b[D": "LEFT", "\x1b[A": "UP", "\x1b[B": "DOWN", "\x1b[H": "HOME",
            "\x1b[F": "END", "\x1b[1~": "HOME", "\x1b[4~": "END", "\x1b[5~": "PGUP", "\x1b[6~": "PGDN",
            "\x1bOC": "RIGHT", "\x1bOD": "LEFT", "\x1bOA": "UP", "\x1bOB": "DOWN", "\x1bOH": "HOME", "\x1bOF": "END"}


def parse_keys(data: bytes) -> list[str]:
    """Key names from the bytes a terminal sent."""
    text = data.decode("utf-8", errors="ignore")
    keys, k = [], 0
    while k < len(text):
        ch = text[k]
        if ch == "\x1b":
            for seq, name in _ESCAPES.items():
                if text.startswith(seq, k):
                    keys.append(name)
                    k += len(seq)
                    break
            else:
                keys.append("ESC")
                k += 1
            continue
        keys.append({"\r": "ENTER", "\n": "ENTER", "\x7f": "BACKSPACE", "\x08": "BACKSPACE"}.get(ch, ch))
        k += 1
    return keys


def interactive(trace: Trace, state: ShowState, stdin: TextIO | None = None, stdout: TextIO | None = None,
                color: bool = True) -> ShowState:
    """Replay on a terminal until q. Restores the terminal however it ends."""
    import termios
    import tty

    stdin = stdin or sys.stdin
    stdout = stdout or sys.stdout
    fd = stdin.fileno()
    saved = termios.tcgetattr(fd)
    stdout.write("\x1b[?1049h\x1b[?25l")  # alternate screen, no cursor
    try:
        tty.setcbreak(fd)
        while not state.quit:
            size = shutil.get_terminal_size((100, 30))
            stdout.write(screen(trace, state, size.lines, size.columns, color))
            stdout.flush()
            data = os.read(fd, 64)
            if not data:
                break
            for key in parse_keys(data):
                state = handle_key(trace, state, key)
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
        stdout.write("\x1b[?25h\x1b[?1049l")
        stdout.flush()
    return state
