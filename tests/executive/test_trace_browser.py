"""The HTML trace viewer in a real headless Chromium (Debian's `chromium`, over the
DevTools protocol; see conftest_trace.py for how it is found or installed).

A screenshot of each page state is kept in tests/artifacts/."""
import json

import pytest

from conftest_trace import ARTIFACTS, browser, chromium, small_run  # noqa: F401  (fixtures; chromium first: no run when it skips)
from executive.trace.model import load_trace

COLORS = {"SUCCESS": (0x2E, 0x9D, 0x44), "FAILURE": (0xD3, 0x3C, 0x3C), "RUNNING": (0x34, 0x70, 0xD6),
          "INVALID": (0xD9, 0xA4, 0x00)}


def cell_centre(page, node_id, index, ticks):
    """Page coordinates of node `node_id`'s cell at tick `index` (the "ticks" axis, zoomed out)."""
    x, y, w, h = page.evaluate(f"""(() => {{
        const r = document.querySelector('.tl-row[data-node="{node_id}"] canvas').getBoundingClientRect();
        return [r.left, r.top, r.width, r.height]; }})()""")
    return x + w * (index + 0.5) / ticks, y + h / 2


def pixel(page, node_id, index, ticks):
    return tuple(page.evaluate(f"""(() => {{
        const c = document.querySelector('.tl-row[data-node="{node_id}"] canvas');
        const x = Math.floor(c.width * ({index} + 0.5) / {ticks}), y = Math.floor(c.height / 2);
        return Array.from(c.getContext('2d').getImageData(x, y, 1, 1).data.slice(0, 3)); }})()"""))


def test_the_viewer_loads_offline_with_a_timeline_row_per_node(chromium, browser, small_run):
    trace = load_trace(small_run)
    requests = []
    page = browser.open((small_run / "trace.html").as_uri())
    browser.send("Network.enable", session=page.session)
    page.evaluate("location.reload()")
    browser.wait_event("Page.loadEventFired", page.session)
    for e in browser.events:
        if e.get("method") == "Network.requestWillBeSent" and e.get("sessionId") == page.session:
            requests.append(e["params"]["request"]["url"])
    assert page.errors() == []
    assert requests and all(u.startswith(("file:", "data:")) for u in requests), requests  # nothing online

    rows = page.evaluate("[...document.querySelectorAll('#rows .tl-row')].map(r => +r.dataset.node)")
    assert rows == [n.id for n in trace.nodes]
    labels = page.evaluate("[...document.querySelectorAll('#rows .tl-label')].map(l => l.textContent)")
    assert [l.split(" ", 1)[1] for l in labels] == [n.name for n in trace.nodes]
    # each ticked node's cell is painted in its status colour. A run has more ticks than
    # the zoomed-out row has pixels, so look where a node kept one status for a few
    # ticks in a row (a pixel then shows that status alone), away from the selected tick
    ticks = len(trace.ticks)
    checked = 0
    for i in (ticks // 3, ticks // 2, 2 * ticks // 3):
        for node in trace.nodes:
            near = [trace.ticks[j].visits.get(node.id) for j in range(i - 3, i + 4)]
            if any(v is None for v in near) or len({v.status for v in near}) != 1:
                continue
            got = pixel(page, node.id, i, ticks)
            assert max(abs(a - b) for a, b in zip(got, COLORS[near[0].status])) < 40, (node.name, i, got)
            checked += 1
    assert checked >= 3
    assert page.evaluate("document.getElementById('tree-title').textContent").startswith(f"Tick 1 of {ticks}")
    page.screenshot(ARTIFACTS / "trace-viewer-loaded.png")


def test_clicking_a_tick_shows_the_tree_blackboard_and_artifacts_of_that_tick(chromium, browser, small_run):
    trace = load_trace(small_run)
    page = browser.open((small_run / "trace.html").as_uri())
    ticks = len(trace.ticks)
    target = trace.ticks[1]  # tick 2: a whole attempt, with pictures
    page.click(*cell_centre(page, 0, target.index, ticks))
    title = page.evaluate("document.getElementById('tree-title').textContent")
    assert title.startswith(f"Tick {target.tick} of {ticks}") and target.status in title
    shown = page.evaluate("""[...document.querySelectorAll('#tree .tn')].map(
        e => [+e.dataset.node, e.dataset.status, e.querySelector('.fb') ? e.querySelector('.fb').textContent : ''])""")
    assert [n for n, _, _ in shown] == [n.id for n in trace.nodes]  # the whole tree, in order
    for node_id, status, feedback in shown:
        visit = target.visits.get(node_id)
        assert status == (visit.status if visit else "")
        assert feedback == (f" -- {visit.feedback}" if visit and visit.feedback else "")
    fresh = page.evaluate("[...document.querySelectorAll('#blackboard tr.fresh')].map(r => r.dataset.key)")
    assert sorted(fresh) == sorted({b["key"] for b in target.blackboard})
    images = page.evaluate("""[...document.querySelectorAll('#artifacts img')].map(
        i => [i.dataset.kind, i.naturalWidth > 0, i.src.startsWith('data:image/png')])""")
    assert [k for k, _, _ in images] == [a["kind"] for a in target.artifacts] and all(ok and d for _, ok, d in images)
    assert page.evaluate("location.hash") == f"#tick={target.tick}"
    events = page.evaluate("[...document.querySelectorAll('#events .ev')].map(e => e.dataset.type)")
    assert events.count("attempt") == sum(1 for e in target.events if e["type"] == "attempt")

    page.key("ArrowRight", "ArrowRight")  # the keyboard steps too
    assert page.evaluate("document.getElementById('tree-title').textContent").startswith(f"Tick {target.tick + 1} ")
    assert page.errors() == []
    page.screenshot(ARTIFACTS / "trace-viewer-tick.png")


def test_the_timeline_zooms_with_the_buttons_and_the_wheel(chromium, browser, small_run):
    page = browser.open((small_run / "trace.html").as_uri() + "#tick=-1")
    ticks = len(load_trace(small_run).ticks)
    assert page.evaluate("document.getElementById('tree-title').textContent").startswith(f"Tick {ticks} ")
    span = lambda: page.evaluate("state.view.b - state.view.a")  # noqa: E731
    assert span() == ticks
    page.click(*page.evaluate("""(() => { const r = document.getElementById('zoom-in').getBoundingClientRect();
        return [r.left + r.width / 2, r.top + r.height / 2]; })()"""))
    zoomed = span()
    assert zoomed < ticks
    x, y = cell_centre(page, 0, 0, ticks)
    browser.send("Input.dispatchMouseEvent", {"type": "mouseWheel", "x": x, "y": y, "deltaX": 0, "deltaY": -300},
                 page.session)
    assert span() < zoomed
    page.evaluate("document.querySelector('input[name=axis][value=time]').click()")
    assert page.evaluate("state.axis") == "time" and span() > 0
    page.evaluate("document.getElementById('zoom-fit').click()")
    assert page.errors() == []
    page.screenshot(ARTIFACTS / "trace-viewer-time-axis.png")


@pytest.mark.slow
def test_a_10_object_run_is_read_by_show_stats_and_html_and_renders(request, tmp_path, browser):
    """The acceptance check: the default demo's trace through every reader and the browser
    (about 20 s: opt in with `-m slow`)."""
    import subprocess
    import sys

    if "slow" not in (request.config.getoption("-m") or ""):
        pytest.skip("the 10-object acceptance run: opt in with -m slow")

    proc = subprocess.run([sys.executable, "-m", "executive.cli", "run", "--runs-dir", str(tmp_path), "--html",
                           "--quiet"], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["objects_total"] == 10
    run = summary["run_dir"]
    for args in (["show", run], ["stats", run], ["html", run, "-o", str(tmp_path / "v.html")],
                 ["export", run, "--format", "chrome", "-o", str(tmp_path / "c.json")]):
        step = subprocess.run([sys.executable, "-m", "executive.cli", "trace", *args], capture_output=True,
                              text=True, timeout=300)
        assert step.returncode == 0, (args, step.stderr)
    assert json.loads((tmp_path / "c.json").read_text())["traceEvents"]
    page = browser.open((tmp_path / "v.html").as_uri())
    trace = load_trace(run)
    assert page.evaluate("document.querySelectorAll('#rows .tl-row').length") == len(trace.nodes)
    assert page.evaluate("document.querySelectorAll('#tree .tn').length") == len(trace.nodes)
    assert page.errors() == []
    page.screenshot(ARTIFACTS / "trace-viewer-10-objects.png")
