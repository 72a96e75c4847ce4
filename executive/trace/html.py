"""`pickfirst trace html`: one self-contained HTML file to replay a trace in a browser.

Everything is inline (CSS, JavaScript, the trace data, and the artifacts as `data:`
URIs), so the file works offline, can be mailed, and opens from any folder. The page:

* a timeline, one row per node (indented as the tree), ticks or time across, each
  cell coloured by the node's status in that tick; zoom with the mouse wheel or the
  + / - / fit buttons, pan by dragging; "ticks" spaces ticks evenly, "time" draws
  each node's span within its tick at its real time;
* clicking a moment (or the arrow keys, "next failure", `#tick=N` in the address)
  selects a tick and shows the tree at that tick with statuses and feedback, the
  blackboard as of that tick (keys written in it highlighted), its events (planner
  decisions, attempts, HAL calls, ...) and its artifacts.
"""
from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Any

from executive.trace.model import Trace, load_trace, relative_time

MAX_EMBED_BYTES = 256 * 1024 * 1024  # artifacts beyond this total are linked, not embedded


def viewer_data(trace: Trace, html_dir: Path | None = None, embed: bool = True) -> dict[str, Any]:
    """What the page's script reads: the tree, the ticks, their events and artifacts."""
    embedded = 0

    def artifact(art: dict[str, Any]) -> dict[str, Any]:
        nonlocal embedded
        out = dict(art)
        path = art.get("path")
        if not path or art.get("error"):
            return out
        file = trace.run_dir / path
        if embed and file.exists() and embedded + file.stat().st_size <= MAX_EMBED_BYTES:
            data = file.read_bytes()
            embedded += len(data)
            mime = "image/png" if file.suffix.lower() == ".png" else "application/octet-stream"
            out["src"] = f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"
        elif file.exists():
            try:
                out["src"] = file.resolve().relative_to(html_dir.resolve()).as_posix() if html_dir else str(file)
            except ValueError:
                out["src"] = file.resolve().as_uri()
        else:
            out["missing"] = True
        return out

    def event(e: dict[str, Any]) -> dict[str, Any]:
        out = {k: v for k, v in e.items() if k not in ("kind",)}
        if "t" in out:
            out["t"] = round(relative_time(trace, float(out["t"])), 6)
        return out

    ticks = []
    for tick in trace.ticks:
        ticks.append({
            "n": tick.tick,
            "a": tick.attempt,
            "t0": round(relative_time(trace, tick.start), 6),
            "t1": round(relative_time(trace, tick.start) + tick.duration_s, 6),
            "d": tick.duration_s,
            "st": tick.status,
            "clock": tick.clock,
            "v": [[v.id, v.status, v.feedback, v.start_us, v.end_us] for v in tick.visits.values()],
            "started": tick.started,
            "stopped": [list(s) for s in tick.stopped],
            "bb": [[b.get("key"), b.get("op"), b.get("by"), b.get("value")] for b in tick.blackboard],
            "ev": [event(e) for e in tick.events],
            "art": [artifact(a) for a in tick.artifacts],
        })
    header = trace.header
    return {
        "meta": {
            "run_id": header.get("run_id") or trace.run_dir.name, "format": header.get("format"),
            "started_utc": header.get("started_utc"), "deployment": header.get("deployment"),
            "task": header.get("task"), "versions": header.get("versions"), "end": trace.end_status(),
            "complete": trace.complete, "torn": trace.torn, "trace": str(trace.path),
        },
        "nodes": [{"id": n.id, "name": n.name, "cls": n.cls, "kind": n.kind, "memory": n.memory,
                   "parent": n.parent, "children": n.children, "depth": n.depth} for n in trace.nodes],
        "ticks": ticks,
        "pending": [event(e) for e in trace.pending_events],
    }


def render_html(trace: Trace, html_dir: Path | None = None, embed: bool = True) -> str:
    data = json.dumps(viewer_data(trace, html_dir, embed), separators=(",", ":"), ensure_ascii=False)
    data = data.replace("<", "\\u003c")  # nothing in the data can close the script element
    title = f"pickfirst trace {trace.header.get('run_id') or trace.run_dir.name}"
    return (_PAGE.replace("__TITLE__", _escape(title)).replace("__STYLE__", _STYLE)
            .replace("__SCRIPT__", _SCRIPT).replace("__DATA__", data))


def write_html(trace_path: Path | str | Trace, out: Path | str, embed: bool = True) -> Path:
    trace = trace_path if isinstance(trace_path, Trace) else load_trace(trace_path)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render_html(trace, out.parent, embed), encoding="utf-8")
    return out


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


_PAGE = """<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="icon" href="data:,">
<title>__TITLE__</title>
<style>__STYLE__</style>
</head>
<body>
<header id="bar">
  <span id="title"></span>
  <span class="group">
    <button id="first" title="first tick (Home)">|&#x25C0;</button>
    <button id="prev" title="previous tick (&larr;)">&#x25C0;</button>
    <button id="next" title="next tick (&rarr;)">&#x25B6;</button>
    <button id="last" title="last tick (End)">&#x25B6;|</button>
    <button id="prev-failure" title="previous failure (F)">&#x2190; failure</button>
    <button id="next-failure" title="next failure (f)">failure &#x2192;</button>
  </span>
  <span class="group">
    <button id="zoom-out" title="zoom out (-)">&minus;</button>
    <button id="zoom-in" title="zoom in (+)">+</button>
    <button id="zoom-fit" title="show the whole run (0)">fit</button>
    <label><input type="radio" name="axis" value="ticks" checked> ticks</label>
    <label><input type="radio" name="axis" value="time"> time</label>
  </span>
  <span class="group"><input id="filter" type="search" placeholder="filter nodes" size="14"></span>
  <span id="status-line"></span>
</header>
<section id="timeline">
  <div id="axis-row" class="tl-head"><div class="tl-label">node</div><canvas id="axis"></canvas></div>
  <div id="rows"></div>
</section>
<main id="panels">
  <section class="panel" id="tree-panel"><h2 id="tree-title"></h2><div id="tree"></div><div id="lifecycle"></div></section>
  <section class="panel" id="bb-panel"><h2>Blackboard <small>as of this tick; written in it highlighted</small></h2><div id="blackboard"></div></section>
  <section class="panel" id="events-panel"><h2>Events</h2><div id="events"></div></section>
  <section class="panel" id="art-panel"><h2>Artifacts</h2><div id="artifacts"></div></section>
</main>
<div id="lightbox" hidden><img alt=""><p></p></div>
<script type="application/json" id="trace-data">__DATA__</script>
<script>__SCRIPT__</script>
</body>
</html>
"""

_STYLE = r"""
:root { --ok:#2e9d44; --fail:#d33c3c; --run:#3470d6; --inv:#d9a400; --dim:#9aa0a6; --bg:#fafafa; --line:#e2e4e8;
        --label:260px; --row:18px; font-family: system-ui, -apple-system, "Segoe UI", sans-serif; font-size: 13px; }
* { box-sizing: border-box; }
body { margin: 0; background: var(--bg); color: #222; }
header#bar { position: sticky; top: 0; z-index: 3; display: flex; flex-wrap: wrap; align-items: center; gap: 10px;
             padding: 6px 10px; background: #263238; color: #eceff1; }
header#bar button { background: #37474f; color: #eceff1; border: 1px solid #546e7a; border-radius: 3px; padding: 2px 7px;
                    cursor: pointer; font-size: 12px; }
header#bar button:hover { background: #455a64; }
header#bar .group { display: inline-flex; gap: 4px; align-items: center; }
#title { font-weight: 600; }
#status-line { margin-left: auto; font-size: 12px; color: #b0bec5; }
#timeline { background: #fff; border-bottom: 1px solid var(--line); max-height: 45vh; overflow-y: auto; user-select: none; }
.tl-row, .tl-head { display: flex; height: var(--row); align-items: stretch; border-bottom: 1px solid #f1f2f4; }
.tl-head { position: sticky; top: 0; background: #fff; z-index: 2; height: 22px; border-bottom: 1px solid var(--line); }
.tl-label { flex: 0 0 var(--label); width: var(--label); overflow: hidden; white-space: nowrap; text-overflow: ellipsis;
            padding: 0 6px; line-height: var(--row); font-size: 12px; border-right: 1px solid var(--line); }
.tl-row.match .tl-label { font-weight: 600; }
.tl-row:hover { background: #f5f8ff; }
.tl-row canvas, .tl-head canvas { flex: 1 1 auto; min-width: 0; height: 100%; display: block; cursor: crosshair; }
#panels { display: grid; grid-template-columns: minmax(360px, 1.3fr) minmax(300px, 1fr); gap: 8px; padding: 8px; }
.panel { background: #fff; border: 1px solid var(--line); border-radius: 4px; padding: 6px 10px; min-width: 0; overflow: auto; max-height: 60vh; }
.panel h2 { font-size: 14px; margin: 2px 0 6px; }
.panel h2 small { font-weight: normal; color: var(--dim); }
#tree { font-family: ui-monospace, "DejaVu Sans Mono", monospace; font-size: 12px; white-space: pre; }
.tn { line-height: 17px; }
.tn .sym { display: inline-block; width: 1.2em; text-align: center; font-weight: bold; }
.tn .fb { color: #555; } .tn .dur { color: var(--dim); }
.tn.unvisited { color: var(--dim); }
.st-SUCCESS .sym { color: var(--ok); } .st-FAILURE .sym { color: var(--fail); }
.st-RUNNING .sym { color: var(--run); } .st-INVALID .sym { color: var(--inv); }
.badge { display: inline-block; padding: 0 6px; border-radius: 8px; color: #fff; font-size: 11px; }
.badge.SUCCESS { background: var(--ok); } .badge.FAILURE { background: var(--fail); }
.badge.RUNNING { background: var(--run); } .badge.INVALID { background: var(--inv); }
table.bb { border-collapse: collapse; width: 100%; font-size: 12px; }
table.bb td { border-bottom: 1px solid #f0f0f0; padding: 2px 4px; vertical-align: top; }
table.bb td.key { font-family: ui-monospace, monospace; white-space: nowrap; }
table.bb tr.fresh { background: #fff7d6; }
table.bb td.val { font-family: ui-monospace, monospace; word-break: break-all; }
table.bb td.when { color: var(--dim); white-space: nowrap; }
details pre { margin: 2px 0; font-size: 11px; white-space: pre-wrap; word-break: break-all; }
.ev { padding: 2px 0; border-bottom: 1px solid #f3f3f3; font-size: 12px; }
.ev.bad { color: var(--fail); }
.ev .t { color: var(--dim); font-family: ui-monospace, monospace; margin-right: 6px; }
#artifacts figure { margin: 0 0 10px; }
#artifacts img { max-width: 100%; image-rendering: pixelated; border: 1px solid var(--line); cursor: zoom-in; }
#artifacts figcaption { font-size: 12px; color: #555; }
#lightbox { position: fixed; inset: 0; background: rgba(0,0,0,.8); z-index: 10; display: flex; flex-direction: column;
            align-items: center; justify-content: center; cursor: zoom-out; }
#lightbox[hidden] { display: none; }
#lightbox img { max-width: 95vw; max-height: 88vh; image-rendering: pixelated; background: #fff; }
#lightbox p { color: #fff; }
.empty { color: var(--dim); font-style: italic; }
"""

_SCRIPT = r"""
"use strict";
const DATA = JSON.parse(document.getElementById("trace-data").textContent);
const NODES = DATA.nodes, TICKS = DATA.ticks;
const COLORS = { SUCCESS: "#2e9d44", FAILURE: "#d33c3c", RUNNING: "#3470d6", INVALID: "#d9a400" };
const SYMBOL = { SUCCESS: "\u2714", FAILURE: "\u2715", RUNNING: "*", INVALID: "-" };
const MARKER = (n) => n.kind === "selector" ? (n.memory ? "{o}" : "[o]") : n.kind === "sequence" ? (n.memory ? "{-}" : "[-]")
  : n.kind === "parallel" ? "/_/" : n.kind === "decorator" ? "-^-" : "-->";
const $ = (id) => document.getElementById(id);
const el = (tag, attrs, ...kids) => {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "class") e.className = v; else if (k === "text") e.textContent = v; else e.setAttribute(k, v);
  }
  for (const k of kids) if (k != null) e.append(k);
  return e;
};

// per tick: node id -> [status, feedback, start_us, end_us]
const VISITS = TICKS.map((t) => { const m = new Map(); for (const v of t.v) m.set(v[0], v); return m; });
const state = { index: 0, axis: "ticks", view: null, filter: "" };

function ms(s) { return s == null ? "" : s >= 1 ? s.toFixed(2) + " s" : (s * 1000).toFixed(1) + " ms"; }
function brief(v) {
  if (v === null || v === undefined) return String(v);
  if (Array.isArray(v)) return "[" + v.map(brief).join(", ") + "]";
  if (typeof v === "object") {
    const keys = Object.keys(v);
    if (keys.length === 2 && "array" in v && "dtype" in v) return v.dtype + "[" + v.array.join("\u00d7") + "]";
    if (keys.length === 2 && "list" in v && "head" in v) return "[" + v.list + " items: " + (v.head.length ? brief(v.head[0]) : "") + ", \u2026]";
    if ("_class" in v) return v._class + "(" + keys.filter((k) => k !== "_class" && k !== "repr").map((k) => k + "=" + brief(v[k])).join(", ") + ")";
    return "{" + keys.map((k) => k + ": " + brief(v[k])).join(", ") + "}";
  }
  if (typeof v === "number") return Number.isInteger(v) ? String(v) : String(+v.toPrecision(5));
  return JSON.stringify(v);
}
function cut(s, n) { return s.length <= n ? s : s.slice(0, n - 1) + "\u2026"; }
function pos(p) { return Array.isArray(p) ? "(" + p.map((x) => (+x).toFixed(3)).join(", ") + ")" : brief(p); }
function describe(e) {
  switch (e.type) {
    case "decision": {
      const alts = e.alternatives || [];
      return `decision: ${alts.length} alternatives of ${e.considered} (${e.suppressed} suppressed)` +
        (alts.length ? ": " + alts.slice(0, 3).map((a) => a.primitive + " " + a.score).join(", ") : "");
    }
    case "attempt": return `attempt ${e.success ? "\u2714" : "\u2715"} ${e.primitive} ${e.reason}, score ${e.score}, ${e.vacuum_kpa} kPa at ${pos(e.position)}`;
    case "rejected": return `rejected: ${e.primitive} ${e.reason}`;
    case "recognition": return `recognition: ${e.name} (${e.confidence}), measured ${e.measured_kg} kg, ${e.views_seen} views` + ("truth" in e ? `, truth ${e.truth}` : "");
    case "place": return `place: ${e.name || "unknown"} -> ${e.bin}, gained ${e.gained_kg} kg, ${e.confirmed ? "confirmed" : "NOT confirmed by the scale"}`;
    case "fault": return `fault: ${e.node}: ${e.device}.${e.operation} ${e.error}: ${e.detail}`;
    case "hal": return `${e.device}.${e.operation}(${cut((e.args || []).map(brief).join(", "), 80)}) ${ms(e.duration_s)} -> ` +
      (e.error ? `${e.error}: ${e.detail}` : cut(brief(e.result), 120));
    default: {
      const rest = Object.assign({}, e); delete rest.type; delete rest.tick; delete rest.t;
      return `${e.type}: ${cut(JSON.stringify(rest), 160)}`;
    }
  }
}
function failed(i, ids) {
  const t = TICKS[i];
  if (ids) return ids.some((id) => { const v = VISITS[i].get(id); return v && v[1] === "FAILURE"; });
  return t.st === "FAILURE" || t.ev.some((e) => e.type === "fault" || (e.type === "hal" && e.error)
    || (e.type === "attempt" && e.success === false));
}
function matching() {
  const p = state.filter.trim().toLowerCase();
  if (!p) return null;
  return NODES.filter((n) => n.name.toLowerCase().includes(p) || n.cls.toLowerCase().includes(p)).map((n) => n.id);
}
function visibleSet() {
  const m = matching();
  if (!m) return null;
  const out = new Set();
  for (const id of m) { let n = NODES[id]; out.add(n.id); while (n.parent != null) { n = NODES[n.parent]; out.add(n.id); } }
  return out;
}

// -- timeline ---------------------------------------------------------------------------
const rows = [];
function buildTimeline() {
  const box = $("rows");
  for (const n of NODES) {
    const label = el("div", { class: "tl-label", title: `${n.name} (${n.cls})`, text: MARKER(n) + " " + n.name });
    label.style.paddingLeft = (6 + 12 * n.depth) + "px";
    const canvas = el("canvas", { class: "tl-canvas", "data-node": String(n.id) });
    const row = el("div", { class: "tl-row", "data-node": String(n.id) }, label, canvas);
    box.append(row);
    rows.push({ node: n, row, canvas });
  }
}
function domain() {
  if (!TICKS.length) return [0, 1];
  return state.axis === "ticks" ? [0, TICKS.length] : [TICKS[0].t0, TICKS[TICKS.length - 1].t1];
}
function view() { if (!state.view) { const [a, b] = domain(); state.view = { a, b }; } return state.view; }
function tickSpan(i) { return state.axis === "ticks" ? [i, i + 1] : [TICKS[i].t0, TICKS[i].t1]; }
function visitSpan(i, v) {
  if (state.axis === "ticks") return [i, i + 1];
  const t = TICKS[i];
  if (v[3] == null || v[4] == null) return [t.t0, t.t1];
  return [t.t0 + v[3] / 1e6, t.t0 + v[4] / 1e6];
}
function sizeCanvas(c) {
  const r = window.devicePixelRatio || 1, w = c.clientWidth, h = c.clientHeight;
  if (c.width !== Math.round(w * r) || c.height !== Math.round(h * r)) { c.width = Math.round(w * r); c.height = Math.round(h * r); }
  const g = c.getContext("2d"); g.setTransform(r, 0, 0, r, 0, 0); return [g, w, h];
}
function firstTickIn(a) {
  // ticks are in time order: binary search the first tick ending after a
  let lo = 0, hi = TICKS.length;
  while (lo < hi) { const mid = (lo + hi) >> 1; if (tickSpan(mid)[1] < a) lo = mid + 1; else hi = mid; }
  return lo;
}
function drawRow(r) {
  const [g, w, h] = sizeCanvas(r.canvas);
  const { a, b } = view(), k = w / (b - a);
  g.clearRect(0, 0, w, h);
  const sel = tickSpan(state.index);
  g.fillStyle = "rgba(52,112,214,0.12)";
  g.fillRect((sel[0] - a) * k, 0, Math.max((sel[1] - sel[0]) * k, 2), h);
  for (let i = firstTickIn(a); i < TICKS.length; i++) {
    const span = tickSpan(i);
    if (span[0] > b) break;
    const v = VISITS[i].get(r.node.id);
    if (!v) continue;
    const [s, e] = visitSpan(i, v);
    let x = (s - a) * k, x2 = (e - a) * k;
    if (state.axis === "ticks") { x += 0.5; x2 -= 0.5; }
    g.fillStyle = COLORS[v[1]] || "#888";
    g.fillRect(x, 3, Math.max(x2 - x, 1), h - 6);
  }
  g.strokeStyle = "#1a4fa8"; g.lineWidth = 1;
  g.strokeRect((sel[0] - a) * k + 0.5, 0.5, Math.max((sel[1] - sel[0]) * k, 2) - 1, h - 1);
}
function drawAxis() {
  const c = $("axis"), [g, w, h] = sizeCanvas(c), { a, b } = view();
  g.clearRect(0, 0, w, h); g.fillStyle = "#555"; g.font = "11px sans-serif"; g.textBaseline = "middle";
  const span = b - a, raw = span / Math.max(w / 70, 1), p = Math.pow(10, Math.floor(Math.log10(raw)));
  const stepv = [1, 2, 5, 10].map((m) => m * p).find((s) => s >= raw) || raw;
  const unit = state.axis === "ticks" ? 1 : 0;
  const st = unit ? Math.max(Math.round(stepv), 1) : stepv;
  for (let x = Math.ceil(a / st) * st; x <= b; x += st) {
    const px = (x - a) * w / span;
    g.fillRect(px, h - 5, 1, 5);
    g.fillText(unit ? "#" + (TICKS[Math.min(Math.floor(x), TICKS.length - 1)] || { n: x }).n : (+x.toFixed(3)) + " s", px + 2, h / 2 - 1);
  }
}
function redraw() { drawAxis(); for (const r of rows) if (!r.row.hidden) drawRow(r); }
function xToDomain(canvas, clientX) {
  const rect = canvas.getBoundingClientRect(), { a, b } = view();
  return a + (clientX - rect.left) / rect.width * (b - a);
}
function tickAt(x) {
  if (state.axis === "ticks") return Math.max(0, Math.min(TICKS.length - 1, Math.floor(x)));
  const i = Math.min(firstTickIn(x), TICKS.length - 1);  // the first tick ending at or after x
  if (x >= TICKS[i].t0 || i === 0) return i;
  return (TICKS[i].t0 - x) < (x - TICKS[i - 1].t1) ? i : i - 1;  // between two ticks: the nearer
}
function zoom(factor, center) {
  const v = view(), [da, db] = domain();
  const c = center == null ? (v.a + v.b) / 2 : center;
  let span = Math.min(Math.max((v.b - v.a) * factor, state.axis === "ticks" ? 2 : 1e-4), (db - da) || 1);
  let a = c - (c - v.a) * span / (v.b - v.a);
  a = Math.max(da, Math.min(a, db - span));
  state.view = { a, b: a + span };
  redraw();
}
function pan(delta) {
  const v = view(), [da, db] = domain(), span = v.b - v.a;
  const a = Math.max(da, Math.min(v.a + delta, db - span));
  state.view = { a, b: a + span }; redraw();
}
function ensureVisible() {
  const v = view(), [s, e] = tickSpan(state.index);
  if (s < v.a || e > v.b) { const span = v.b - v.a; pan((s + e) / 2 - span / 2 - v.a); }
}

// -- panels -----------------------------------------------------------------------------
function renderTree() {
  const i = state.index, t = TICKS[i], visits = VISITS[i], vis = visibleSet(), matches = new Set(matching() || []);
  $("tree-title").replaceChildren(`Tick ${t.n} of ${TICKS[TICKS.length - 1].n} ` + (t.a != null ? `· attempt ${t.a} ` : ""),
    el("span", { class: "badge " + t.st, text: t.st }),
    el("small", { text: `  ${ms(t.d)} at +${t.t0.toFixed(3)} s` + (t.clock != null ? `, clock ${(+t.clock).toFixed(2)} s` : "") }));
  const box = $("tree"); box.replaceChildren();
  const walk = (id, prefix, branch) => {
    const n = NODES[id], v = visits.get(id);
    const line = el("div", { class: "tn " + (v ? "st-" + v[1] : "unvisited"), "data-node": String(id), "data-status": v ? v[1] : "" });
    line.append(prefix + branch + MARKER(n) + " ");
    line.append(el("span", { class: "name", text: n.name }));
    if (matches.has(id)) line.lastChild.style.fontWeight = "bold";
    line.append(" ", el("span", { class: "sym", text: v ? SYMBOL[v[1]] || "?" : "\u00b7" }));
    if (v && v[2]) line.append(el("span", { class: "fb", text: " -- " + v[2] }));
    if (v && v[3] != null && n.kind === "behaviour") line.append(el("span", { class: "dur", text: " [" + ms((v[4] - v[3]) / 1e6) + "]" }));
    box.append(line);
    const kids = n.children.filter((c) => !vis || vis.has(c));
    const childPrefix = prefix + (branch === "" ? "" : branch === "\u2514\u2500\u2500 " ? "    " : "\u2502   ");
    kids.forEach((c, k) => walk(c, childPrefix, k === kids.length - 1 ? "\u2514\u2500\u2500 " : "\u251c\u2500\u2500 "));
  };
  for (const n of NODES) if (n.parent == null && (!vis || vis.has(n.id))) walk(n.id, "", "");
  const life = $("lifecycle"); life.replaceChildren();
  const name = (id) => (NODES[id] || { name: id }).name;
  if (t.started.length) life.append(el("div", { text: "started: " + t.started.map(name).join(", ") }));
  if (t.stopped.length) life.append(el("div", { text: "stopped: " + t.stopped.map(([id, s]) => `${name(id)} (${s})`).join(", ") }));
}
function renderBlackboard() {
  const i = state.index, board = new Map();
  for (let k = 0; k <= i; k++) for (const [key, op, by, value] of TICKS[k].bb) {
    if (op === "unset") board.delete(key); else board.set(key, { op, by, value, tick: TICKS[k].n, fresh: k === i });
  }
  const box = $("blackboard");
  if (!board.size) { box.replaceChildren(el("div", { class: "empty", text: "nothing written yet" })); return; }
  const table = el("table", { class: "bb" });
  for (const key of [...board.keys()].sort()) {
    const b = board.get(key), text = brief(b.value);
    const val = el("td", { class: "val" });
    if (text.length > 90) {
      val.append(el("details", {}, el("summary", { text: cut(text, 90) }), el("pre", { text: JSON.stringify(b.value, null, 1) })));
    } else val.textContent = text;
    table.append(el("tr", { class: b.fresh ? "fresh" : "", "data-key": key }, el("td", { class: "key", text: key }), val,
      el("td", { class: "when", text: `tick ${b.tick}, ${b.by}` })));
  }
  box.replaceChildren(table);
}
function renderEvents() {
  const t = TICKS[state.index], box = $("events"); box.replaceChildren();
  const evs = t.ev.slice();
  if (state.index === TICKS.length - 1 && DATA.pending.length) evs.push(...DATA.pending.map((e) => Object.assign({ after: true }, e)));
  if (!evs.length) { box.append(el("div", { class: "empty", text: "no events in this tick" })); return; }
  const hal = evs.filter((e) => e.type === "hal");
  let halBox = null;
  if (hal.length) {
    const errs = hal.filter((e) => e.error).length, total = hal.reduce((s, e) => s + (e.duration_s || 0), 0);
    halBox = el("details", {}, el("summary", { text: `${hal.length} HAL calls, ${total.toFixed(3)} s, ${errs} errors` }));
  }
  for (const e of evs) {
    const bad = e.type === "fault" || e.error || e.success === false;
    const line = el("div", { class: "ev" + (bad ? " bad" : ""), "data-type": e.type },
      el("span", { class: "t", text: (e.t != null ? "+" + e.t.toFixed(3) : "") }), (e.after ? "(unfinished tick) " : "") + describe(e));
    if (e.type === "hal") { halBox.append(line); if (e.error) box.append(line.cloneNode(true)); } else box.append(line);
  }
  if (halBox) box.append(halBox);
}
function renderArtifacts() {
  const t = TICKS[state.index], box = $("artifacts"); box.replaceChildren();
  if (!t.art.length) { box.append(el("div", { class: "empty", text: "no artifacts in this tick" })); return; }
  for (const a of t.art) {
    if (a.error || a.missing || !a.src) {
      box.append(el("div", { class: "empty", text: `${a.kind}: ${a.error || "file missing: " + a.path}` })); continue;
    }
    const img = el("img", { src: a.src, alt: a.caption || a.kind, "data-kind": a.kind });
    img.addEventListener("click", () => { const lb = $("lightbox"); lb.querySelector("img").src = a.src; lb.querySelector("p").textContent = a.caption || ""; lb.hidden = false; });
    box.append(el("figure", {}, img, el("figcaption", { text: `${a.kind}: ${a.caption || ""} (${a.path})` })));
  }
}
function select(i, scroll) {
  if (!TICKS.length) return;
  state.index = Math.max(0, Math.min(TICKS.length - 1, i));
  if (scroll !== false) ensureVisible();
  renderTree(); renderBlackboard(); renderEvents(); renderArtifacts(); redraw();
  history.replaceState(null, "", "#tick=" + TICKS[state.index].n);
  $("status-line").textContent = `${DATA.meta.end}`;
}
function applyFilter() {
  const vis = visibleSet(), m = new Set(matching() || []);
  for (const r of rows) { r.row.hidden = !!vis && !vis.has(r.node.id); r.row.classList.toggle("match", m.has(r.node.id)); }
  select(state.index, false);
}
function failureJump(dir) {
  const ids = matching();
  for (let i = state.index + dir; i >= 0 && i < TICKS.length; i += dir) if (failed(i, ids)) { select(i); return; }
  $("status-line").textContent = `no failure ${dir > 0 ? "after" : "before"} tick ${TICKS[state.index].n}`;
}

function init() {
  const m = DATA.meta;
  document.title = `pickfirst trace ${m.run_id}`;
  $("title").textContent = `pickfirst trace ${m.run_id}` + (m.deployment ? ` \u2014 ${m.deployment.name || ""}` : "") +
    ` \u2014 ${TICKS.length} ticks` + (m.complete ? "" : " (incomplete)");
  buildTimeline();
  if (!TICKS.length) { $("tree").textContent = "this trace has no ticks"; return; }
  $("first").onclick = () => select(0); $("last").onclick = () => select(TICKS.length - 1);
  $("prev").onclick = () => select(state.index - 1); $("next").onclick = () => select(state.index + 1);
  $("next-failure").onclick = () => failureJump(1); $("prev-failure").onclick = () => failureJump(-1);
  $("zoom-in").onclick = () => zoom(1 / 1.6); $("zoom-out").onclick = () => zoom(1.6);
  $("zoom-fit").onclick = () => { state.view = null; redraw(); };
  for (const r of document.querySelectorAll("input[name=axis]")) r.onchange = (ev) => { state.axis = ev.target.value; state.view = null; redraw(); };
  $("filter").oninput = (ev) => { state.filter = ev.target.value; applyFilter(); };
  $("lightbox").onclick = () => { $("lightbox").hidden = true; };
  let drag = null;
  const tl = $("timeline");
  tl.addEventListener("mousedown", (ev) => { if (ev.target.tagName === "CANVAS") drag = { x: ev.clientX, moved: false, canvas: ev.target }; });
  window.addEventListener("mousemove", (ev) => {
    if (!drag) return;
    const dx = ev.clientX - drag.x;
    if (Math.abs(dx) > 3) drag.moved = true;
    if (drag.moved) { const v = view(); pan(-dx / drag.canvas.getBoundingClientRect().width * (v.b - v.a)); drag.x = ev.clientX; }
  });
  window.addEventListener("mouseup", (ev) => {
    if (drag && !drag.moved) select(tickAt(xToDomain(drag.canvas, ev.clientX)), false);
    drag = null;
  });
  tl.addEventListener("wheel", (ev) => {
    if (ev.target.tagName !== "CANVAS") return;
    ev.preventDefault();
    if (ev.shiftKey || Math.abs(ev.deltaX) > Math.abs(ev.deltaY)) { const v = view(); pan((ev.deltaX || ev.deltaY) / 500 * (v.b - v.a)); return; }
    zoom(ev.deltaY > 0 ? 1.25 : 0.8, xToDomain(ev.target, ev.clientX));
  }, { passive: false });
  window.addEventListener("keydown", (ev) => {
    if (ev.target.tagName === "INPUT") return;
    const keys = { ArrowRight: () => select(state.index + 1), ArrowLeft: () => select(state.index - 1), Home: () => select(0),
      End: () => select(TICKS.length - 1), f: () => failureJump(1), F: () => failureJump(-1), "+": () => zoom(1 / 1.6),
      "=": () => zoom(1 / 1.6), "-": () => zoom(1.6), "0": () => { state.view = null; redraw(); },
      Escape: () => { $("lightbox").hidden = true; }, "/": () => { ev.preventDefault(); $("filter").focus(); } };
    if (keys[ev.key]) { keys[ev.key](); if (ev.key.startsWith("Arrow")) ev.preventDefault(); }
  });
  window.addEventListener("resize", redraw);
  const h = /tick=(-?\d+)/.exec(location.hash);
  let start = 0;
  if (h) { const n = +h[1]; const k = n < 0 ? TICKS.length + n : TICKS.findIndex((t) => t.n === n); if (k >= 0) start = k; }
  select(start);
}
init();
"""
