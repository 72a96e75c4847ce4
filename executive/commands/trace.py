"""`pickfirst trace`: read a run's trace (docs/trace-format.md).

    pickfirst trace show RUN [--tick N] [--failures] [--filter NAME] [--hal] [--plain]
    pickfirst trace stats RUN [--json]
    pickfirst trace html RUN [-o FILE]
    pickfirst trace export RUN --format chrome|py_trees_js [-o FILE]

RUN is a run directory, a trace file, a run id under --runs-dir (default: runs), or
`latest` (the newest run there). `show` is an interactive replay on a terminal and
plain text when piped (or with --plain).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from executive.commands.arg_types import output_file, output_file_or_stdout

EXIT_NO_TRACE = 2


def register(subparsers: argparse._SubParsersAction) -> None:
    trace = subparsers.add_parser("trace", help="replay, summarise or export a run's trace",
                                  description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = trace.add_subparsers(dest="trace_command", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("run", help="run directory, trace.jsonl, run id under --runs-dir, or 'latest'")
        p.add_argument("--runs-dir", type=Path, default=Path("runs"), help="where run ids are looked up (default: runs)")

    show = sub.add_parser("show", help="the tree at each tick; interactive on a terminal")
    common(show)
    show.add_argument("--tick", type=int, help="this tick only (negative: from the end, -1 = last); "
                                               "interactive: start here")
    show.add_argument("--failures", action="store_true", help="only the ticks that failed (with --filter: "
                                                              "where a matching node failed)")
    show.add_argument("--filter", default="", metavar="NAME", help="show only nodes whose name contains NAME "
                                                                   "(and their ancestors)")
    show.add_argument("--hal", action="store_true", help="list every HAL call of a tick")
    show.add_argument("--attempt", type=int, metavar="N", help="only the ticks of attempt cycle N")
    show.add_argument("--plain", action="store_true", help="plain text even on a terminal")
    show.add_argument("--color", choices=("auto", "always", "never"), default="auto", help="colour (default: auto)")
    show.set_defaults(func=cmd_show)

    stats = sub.add_parser("stats", help="per node, per primitive and per device numbers")
    common(stats)
    stats.add_argument("--json", action="store_true", help="machine-readable output")
    stats.set_defaults(func=cmd_stats)

    html = sub.add_parser("html", help="a self-contained HTML viewer (timeline, tree, blackboard, artifacts)")
    common(html)
    html.add_argument("-o", "--output", type=output_file, help="the HTML file (default: <run dir>/trace.html)")
    html.add_argument("--link-artifacts", action="store_true",
                      help="refer to artifact files by relative path instead of embedding them")
    html.set_defaults(func=cmd_html)

    export = sub.add_parser("export", help="Chrome trace-event JSON (Perfetto) or py_trees_js snapshots")
    common(export)
    export.add_argument("--format", choices=("chrome", "py_trees_js"), default="chrome", help="(default: chrome)")
    export.add_argument("-o", "--output", default="-", type=output_file_or_stdout, help="file to write, - for stdout (default)")
    export.set_defaults(func=cmd_export)


def resolve_trace(run: str, runs_dir: Path) -> Path:
    """The trace file RUN names (see the module docstring); raises FileNotFoundError."""
    candidates = []
    if run in ("latest", "last"):
        runs = sorted((d for d in runs_dir.glob("*") if (d / "trace.jsonl").exists()),
                      key=lambda d: (d / "trace.jsonl").stat().st_mtime)
        if not runs:
            raise FileNotFoundError(f"no runs with a trace under {runs_dir}")
        return runs[-1] / "trace.jsonl"
    for path in (Path(run), runs_dir / run):
        candidates.append(path)
        if path.is_dir() and (path / "trace.jsonl").exists():
            return path / "trace.jsonl"
        if path.is_file():
            return path
    raise FileNotFoundError("no trace at " + " or ".join(str(p) for p in candidates))


def _load(args: argparse.Namespace):
    from executive.trace.model import TraceError, load_trace

    try:
        return load_trace(resolve_trace(args.run, args.runs_dir))
    except (FileNotFoundError, TraceError) as exc:
        print(f"pickfirst: {exc}", file=sys.stderr)
        return None


def cmd_show(args: argparse.Namespace) -> int:
    from executive.trace import show as trace_show
    from executive.trace.model import matching_nodes

    trace = _load(args)
    if trace is None:
        return EXIT_NO_TRACE
    if not trace.ticks:
        print(f"pickfirst: {trace.path}: no ticks recorded ({trace.end_status()})", file=sys.stderr)
        return 1
    if args.filter and not matching_nodes(trace, args.filter):
        print(f"pickfirst: no node matches {args.filter!r}", file=sys.stderr)
        return 1
    try:
        start = trace.index_of_tick(args.tick) if args.tick is not None else 0
    except IndexError as exc:
        print(f"pickfirst: {exc}", file=sys.stderr)
        return 1
    tty = sys.stdout.isatty() and sys.stdin.isatty()
    color = args.color == "always" or (args.color == "auto" and sys.stdout.isatty())
    if tty and not args.plain and not args.failures and args.attempt is None:
        state = trace_show.ShowState(index=start, pattern=args.filter, show_hal=args.hal)
        trace_show.interactive(trace, state, color=color)
        return 0
    if args.tick is not None:
        indices = [start]
    else:
        nodes = matching_nodes(trace, args.filter) if args.filter else None
        indices = [t.index for t in trace.ticks if (not args.failures or t.failed(nodes))
                   and (args.attempt is None or t.attempt == args.attempt)]
        if args.attempt is not None and not indices:
            print(f"pickfirst: no ticks of attempt {args.attempt}", file=sys.stderr)
            return 1
    try:
        trace_show.plain(trace, indices, sys.stdout, color=color, pattern=args.filter, show_hal=args.hal)
    except BrokenPipeError:  # `| head`
        sys.stderr.close()
    return 0


def cmd_stats(args: argparse.Namespace) -> int:
    from executive.trace.stats import compute_stats, format_stats

    trace = _load(args)
    if trace is None:
        return EXIT_NO_TRACE
    stats = compute_stats(trace)
    sys.stdout.write(json.dumps(stats, indent=2) + "\n" if args.json else format_stats(stats))
    return 0


def cmd_html(args: argparse.Namespace) -> int:
    from executive.trace.html import write_html

    trace = _load(args)
    if trace is None:
        return EXIT_NO_TRACE
    out = args.output or trace.run_dir / "trace.html"
    write_html(trace, out, embed=not args.link_artifacts)
    print(out)
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from executive.trace.export import chrome_trace, pytrees_js_snapshots

    trace = _load(args)
    if trace is None:
        return EXIT_NO_TRACE
    data = chrome_trace(trace) if args.format == "chrome" else pytrees_js_snapshots(trace)
    text = json.dumps(data, separators=(",", ":")) + "\n"
    if args.output == "-":
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text, encoding="utf-8")
        print(args.output, file=sys.stderr)
    return 0
