"""The viewer in a real browser: the replay page of a run, and the live page during one."""

from __future__ import annotations

import io
import json
import os
import shutil
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest
from browser import LABEL_BOXES, NODE_STATES, browser_context, page  # noqa: F401 - fixtures
from episodes import WrongYawRun
from PIL import Image
from three_holes import three_holes_config

from bt_insert.cli import main
from bt_insert.factory import build_cell
from bt_insert.runner import EpisodeResult, RunningEpisode, build_context, run_tree
from bt_insert.status import collapse_tree, read_log, select_tick
from bt_insert.trees.insertion import create_root
from bt_insert.viewer.live import LiveServer

WAIT_MS = 30_000
LIVE_BOUND_S = 900.0
"""Bound on every wait of the live test: generous, only there so that a broken run or
page fails the test instead of hanging it (a loaded machine may be many times slower)."""


@pytest.fixture(scope="module")
def episode(wrong_yaw_run: WrongYawRun) -> Path:
    """One simulated episode's output folder: a wrong first yaw, then the insertion."""
    attempts = wrong_yaw_run.result.attempts
    assert [a.outcome for a in attempts][-1] == "inserted" and len(attempts) > 1
    return wrong_yaw_run.out


LEGIBLE_PX = 12.0
"""Least height of a label's text box (the font's ascent to descent) in the default view."""
LEGIBLE_INK_PX = 11
"""Least height of a label's drawn pixels (tallest glyph to the underline) in a screenshot."""


def _wait_drawn(tab: Any, count: int) -> None:
    tab.wait_for_function(
        "(n) => document.querySelectorAll('.html-element').length === n",
        arg=count,
        timeout=WAIT_MS,
    )


def _check_tick(tab: Any, snap: dict[str, Any], choices: Mapping[str, bool] | None = None) -> None:
    """Shows ``snap``'s tick; the page draws what the Python collapsed view shows."""
    shown = tab.evaluate(f"window.btViewer.showTick({snap['tick']})")
    assert tab.evaluate(f"window.btViewer.snapshots[{shown}].tick") == snap["tick"]
    view = collapse_tree(snap, choices)
    _wait_drawn(tab, len(view.shown))
    drawn = {node["id"]: node for node in tab.evaluate(NODE_STATES)}
    assert set(drawn) == set(view.shown)
    for node_id in view.shown:
        node = snap["behaviours"][node_id]
        assert drawn[node_id]["name"] == node["name"]
        assert drawn[node_id]["status"] == node["status"], (snap["tick"], node["name"])
    assert tab.evaluate("window.btViewer.drawn.collapsed") == view.collapsed
    for node_id, hidden in view.collapsed.items():  # one node, carrying the subtree's status
        status = snap["behaviours"][node_id]["status"]
        # py_trees_js breaks a details line where it would elide it; it shows on one line.
        assert " ".join(drawn[node_id]["detail"].split()) == f"+{hidden} collapsed, {status}"
    assert tab.inner_text("#bt-tick") == f"tick {snap['tick']}"


def _running_tip(snap: Mapping[str, Any]) -> list[str]:
    """The deepest behaviour of the collapsed view ticked on this tick, a running one if
    any, and its siblings."""
    view = collapse_tree(snap)
    parent = {c: p for p in view.shown for c in snap["behaviours"][p]["children"]}
    depth = {snap["root"]: 0}
    for node_id in view.shown[1:]:
        depth[node_id] = depth[parent[node_id]] + 1
    visited = [i for i in view.shown if i in snap["visited_path"]]
    running = [i for i in visited if snap["behaviours"][i]["status"] == "RUNNING"]
    tip = max(running or visited, key=lambda i: depth[i])
    return [i for i in view.shown if parent.get(i) == parent[tip]]


def _ink_height(shot: Image.Image, label: Mapping[str, Any]) -> int:
    """Rows of a label's text box in a screenshot holding text pixels (the labels are
    light grey or white on the dark node box)."""
    box = (int(label["left"]), int(label["top"]), int(label["right"]) + 1, int(label["bottom"]) + 1)
    crop = shot.crop(box)
    pixels = crop.load()
    assert pixels is not None
    width, height = crop.size
    rows = [y for y in range(height) if max(pixels[x, y] for x in range(width)) > 120]
    return rows[-1] - rows[0] + 1 if rows else 0


def _centre(label: Mapping[str, Any]) -> tuple[float, float]:
    return (label["left"] + label["right"]) / 2, (label["top"] + label["bottom"]) / 2


def _labels(tab: Any) -> dict[str, dict[str, Any]]:
    return {label["id"]: label for label in tab.evaluate(LABEL_BOXES)}


@pytest.fixture(scope="module")
def replay(episode: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The episode's replay page."""
    html = tmp_path_factory.mktemp("replay") / "view.html"
    assert main(["view", str(episode / "ticks.jsonl"), "--out", str(html)]) == 0
    return html


def _open(tab: Any, html: Path) -> None:
    tab.goto(html.as_uri())
    tab.wait_for_function("window.btViewer && window.btViewer.ready", timeout=WAIT_MS)


def _spiral_tick(snaps: list[dict[str, Any]]) -> int:
    return next(
        s["tick"]
        for s in snaps
        if any(
            n["name"].startswith("Spiral") and n["status"] == "RUNNING"
            for n in s["behaviours"].values()
        )
    )


def test_replay_page_shows_every_behaviour_status_blackboard_and_timeline(
    episode: Path,
    page: Any,  # noqa: F811 - the fixture
) -> None:
    html = episode / "view.html"
    assert main(["view", str(episode / "ticks.jsonl"), "--out", str(html)]) == 0
    snaps = read_log(episode / "ticks.jsonl")
    page.goto(html.as_uri())
    page.wait_for_function("window.btViewer && window.btViewer.ready", timeout=WAIT_MS)
    # The page's JavaScript rebuilds every tick exactly as the Python reader does.
    assert json.loads(page.evaluate("JSON.stringify(window.btViewer.snapshots)")) == snaps
    # Several ticks: the start, perception, an attempt running, a failed attempt, the end.
    failed_tick = next(
        s["tick"]
        for s in snaps
        if any(
            n["name"] == "Attempt 1 1" and n["status"] == "FAILURE"
            for n in s["behaviours"].values()
        )
    )
    attempt_tick = _spiral_tick(snaps)
    ticks = (snaps[0]["tick"], snaps[len(snaps) // 3]["tick"], attempt_tick, failed_tick)
    for tick in (*ticks, snaps[-1]["tick"]):
        _check_tick(page, select_tick(snaps, tick))
    # The timeline has one marker per logged tick; clicking one shows that tick.
    markers = page.locator(".bt-marker")
    assert markers.count() == len(snaps)
    markers.nth(5).dispatch_event("click")
    assert page.inner_text("#bt-tick") == f"tick {snaps[5]['tick']}"
    # The blackboard: py_trees_js's view of the visited behaviours' keys, and the full table.
    page.evaluate(f"window.btViewer.showTick({attempt_tick})")
    snap = select_tick(snaps, attempt_tick)
    visited_keys = {
        key
        for node_id in snap["visited_path"]
        for key in snap["blackboard"]["behaviours"].get(node_id, {})
    }
    view = page.inner_text("#blackboard_view")
    assert "Blackboard View" in view and visited_keys
    assert all(f"{key}:" in view for key in visited_keys)
    table = page.inner_text("#bt-blackboard")
    assert all(key in table for key in snap["blackboard"]["data"])
    # The annotated overview is inlined.
    assert page.evaluate("document.getElementById('bt-overview').naturalWidth") > 0
    page.evaluate(f"window.btViewer.showTick({failed_tick})")
    shot = episode / "viewer.png"
    page.screenshot(path=str(shot))
    assert shot.read_bytes().startswith(b"\x89PNG")
    docs = os.environ.get("BT_INSERT_DOCS")
    if docs:  # make docs-images: the pictures in docs/
        Path(docs).mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, Path(docs) / "viewer.png")
        shutil.copy(episode / "overview.png", Path(docs) / "overview.png")


def test_the_default_view_opens_on_the_running_branch_with_legible_labels(
    episode: Path,
    replay: Path,
    page: Any,  # noqa: F811 - the fixture
) -> None:
    _open(page, replay)
    snaps = read_log(episode / "ticks.jsonl")
    # The page opens on the last tick; then a tick with the spiral running.
    for tick in (snaps[-1]["tick"], _spiral_tick(snaps)):
        _check_tick(page, select_tick(snaps, tick))
        snap = select_tick(snaps, tick)
        labels = _labels(page)
        # The running branch's tip and its siblings are in view, every label in view legible.
        assert all(labels[i]["in_view"] for i in _running_tip(snap)), tick
        in_view = [label for label in labels.values() if label["in_view"]]
        assert len(in_view) >= len(collapse_tree(snap).shown) // 2
        assert min(label["bottom"] - label["top"] for label in in_view) >= LEGIBLE_PX
        assert min(label["font_px"] for label in in_view) >= LEGIBLE_PX
        shot = Image.open(io.BytesIO(page.screenshot())).convert("L")
        ink = {label["name"]: _ink_height(shot, label) for label in in_view}
        assert min(ink.values()) >= LEGIBLE_INK_PX, ink


def test_zoom_and_pan_anywhere_and_the_readers_choices_hold_for_every_tick(
    episode: Path,
    replay: Path,
    page: Any,  # noqa: F811 - the fixture
) -> None:
    snaps = read_log(episode / "ticks.jsonl")
    snap = select_tick(snaps, _spiral_tick(snaps))
    _open(page, replay)
    _check_tick(page, snap)
    labels = _labels(page)
    # A click on a collapsed composite opens it; it stays where it was on the screen.
    closed = next(i for i in collapse_tree(snap).collapsed if labels[i]["in_view"])
    before = _centre(labels[closed])
    page.mouse.click(*before)
    page.wait_for_function("(id) => window.btViewer.choices[id] === true", arg=closed)
    _check_tick(page, snap, {closed: True})
    after = _centre(_labels(page)[closed])
    assert abs(after[0] - before[0]) < 1 and abs(after[1] - before[1]) < 1
    # The choice holds at every tick the behaviour is in, until it is clicked again.
    later = next(s for s in reversed(snaps) if closed in s["behaviours"] and s is not snap)
    _check_tick(page, later, {closed: True})
    _check_tick(page, snap, {closed: True})
    page.mouse.click(*_centre(_labels(page)[closed]))
    page.wait_for_function("(id) => window.btViewer.choices[id] === false", arg=closed)
    _check_tick(page, snap, {closed: False})
    # The wheel zooms over a node, about the pointer: the node stays under it.
    choices = page.evaluate("window.btViewer.choices")
    target = next(i for i, label in _labels(page).items() if label["in_view"])
    x, y = _centre(_labels(page)[target])
    page.mouse.move(x, y)
    scale = page.evaluate("window.btViewer.paper.scale().sx")
    page.mouse.wheel(0, -240)
    page.wait_for_function("(s) => window.btViewer.paper.scale().sx > s", arg=scale)
    zoomed = _centre(_labels(page)[target])
    # py_trees_js' labels have fixed 5 px margins, which do not scale.
    assert abs(zoomed[0] - x) < 4 and abs(zoomed[1] - y) < 4
    assert not page.evaluate("window.btViewer.autoView")
    page.mouse.wheel(0, 480)
    page.wait_for_function("(s) => window.btViewer.paper.scale().sx < s", arg=scale)
    # A drag pans, started over a node too, and opens or closes nothing.
    x, y = _centre(_labels(page)[target])
    start = page.evaluate("window.btViewer.paper.translate()")
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + 150, y + 100, steps=6)
    page.mouse.up()
    moved = page.evaluate("window.btViewer.paper.translate()")
    assert moved["tx"] - start["tx"] == pytest.approx(150)
    assert moved["ty"] - start["ty"] == pytest.approx(100)
    assert page.evaluate("window.btViewer.choices") == choices
    # A double click on the background goes back to the default view, choices kept.
    canvas = page.locator("#bt-canvas-box").bounding_box()
    page.mouse.dblclick(canvas["x"] + 6, canvas["y"] + 6)
    page.wait_for_function("window.btViewer.autoView", timeout=WAIT_MS)
    assert page.evaluate("window.btViewer.paper.scale().sx") == pytest.approx(0.9)
    assert page.evaluate("window.btViewer.choices") == choices
    # "default view" forgets them.
    page.click("#bt-default-view")
    assert page.evaluate("window.btViewer.choices") == {}
    _check_tick(page, snap)


PWN = "<img src=x onerror=\"window.pwned=(window.pwned||[]).concat('{}')\">"
"""Markup that runs script if a page writes it as HTML; names the place it came through."""
BREAKOUT = "</script><script>window.pwned=['breakout']</script><!-- and --> &amp;"
"""Text that ends or hides the script element a page embeds its JSON in."""


def _hostile_log(path: Path) -> Path:
    """A tick log whose every string that reaches the page carries markup."""
    ident = PWN.format("id")
    child = {"id": ident, "status": "RUNNING", "name": PWN.format("name"), "children": []}
    child["details"] = PWN.format("details")
    child["data"] = {PWN.format("data key"): PWN.format("data value"), "Feedback": BREAKOUT}
    folded = PWN.format("folded id")
    grandchild = {"id": PWN.format("leaf id"), "status": "SUCCESS", "name": PWN.format("leaf")}
    grandchild |= {"children": [], "data": {}}
    composite = {"id": folded, "status": "FAILURE", "name": PWN.format("folded")}
    composite |= {"children": [grandchild["id"]], "data": {"Type": "Sequence"}}
    root = {"id": "root", "status": "RUNNING", "name": BREAKOUT, "children": [ident, folded]}
    root["data"] = {"Type": "Sequence"}
    board = {
        "behaviours": {ident: {PWN.format("board key"): "w"}},
        "data": {PWN.format("board key"): PWN.format("board value")},
    }
    activity = [
        '<span style="color:cyan;">key</span>: WRITE',
        PWN.format("activity") + '<span style="color:red;" onclick="x">shown</span>',
    ]
    behaviours = {"root": root, ident: child, folded: composite, grandchild["id"]: grandchild}
    line = {"tick": 1, "time_s": 0.5, "root": "root", "behaviours": behaviours}
    line |= {"visited_path": ["root", ident], "blackboard": board, "activity": activity}
    path.write_text(json.dumps(line) + "\n")
    return path


def test_no_log_string_runs_as_script_or_breaks_the_page(
    tmp_path: Path,
    page: Any,  # noqa: F811 - the fixture
) -> None:
    log = _hostile_log(tmp_path / "ticks.jsonl")
    html = tmp_path / "view.html"
    assert main(["view", str(log), "--out", str(html)]) == 0
    embedded = html.read_text().split('id="bt-log">', 1)[1].split("</script>", 1)[0]
    assert "<" not in embedded and json.loads(embedded) == read_log(log)
    page.goto(html.as_uri())
    page.wait_for_function("window.btViewer && window.btViewer.ready", timeout=WAIT_MS)
    assert json.loads(page.evaluate("JSON.stringify(window.btViewer.snapshots)")) == read_log(log)
    _wait_drawn(page, 3)  # the root, its leaf, and the composite not ticked, collapsed
    # A click opens the collapsed one: its id, escaped for py_trees_js, maps back.
    folded = PWN.format("folded id")
    page.mouse.click(*_centre(_labels(page)[folded]))
    _wait_drawn(page, 4)
    assert page.evaluate("Object.keys(window.btViewer.choices)") == [folded]
    # Nothing was parsed as markup: no element came out of a log string, no script ran.
    assert page.evaluate("window.pwned") is None
    assert page.evaluate("document.querySelectorAll('body img:not(#bt-overview)').length") == 0
    assert page.evaluate("document.scripts.length") == 10  # the page's own
    # Every string shows as the text it is, where the page and py_trees_js put it.
    names = {node["name"] for node in page.evaluate(NODE_STATES)}
    assert names == {BREAKOUT, PWN.format("name"), PWN.format("folded"), PWN.format("leaf")}
    tooltips = page.evaluate(
        "Array.from(document.querySelectorAll('.html-tooltip')).map((e) => e.textContent)"
    )
    assert any(PWN.format("data key") + ": " + PWN.format("data value") in t for t in tooltips)
    assert any("#" + PWN.format("id") in t for t in tooltips)
    activity = page.inner_text("#activity_view")
    assert "key: WRITE" in activity and "shown" in activity
    assert page.evaluate("document.querySelectorAll('#activity_view span[onclick]').length") == 0
    assert PWN.format("board key") + ": " + PWN.format("board value") in page.inner_text(
        "#blackboard_view"
    )
    assert PWN.format("board value") in page.inner_text("#bt-blackboard")
    assert BREAKOUT in page.inner_text("#bt-phase")


class _Gate:
    """Holds the run at one tick until the test has looked at the live page."""

    def __init__(self, tick: int) -> None:
        self.tick = tick
        self.reached = threading.Event()
        self.release = threading.Event()
        self.logged_tick = -1

    def started(self, episode: RunningEpisode) -> None:
        pass

    def ticked(self, episode: RunningEpisode) -> None:
        if episode.tree.count == self.tick:
            assert episode.log.last is not None
            self.logged_tick = episode.log.last["tick"]
            self.reached.set()
            assert self.release.wait(LIVE_BOUND_S), "the test never released the run"

    def finished(self, episode: RunningEpisode, result: EpisodeResult | None) -> None:
        pass


@pytest.mark.episode
def test_live_page_follows_the_run_and_ends_with_it(tmp_path: Path, page: Any) -> None:  # noqa: F811
    config = three_holes_config()
    server = LiveServer(0).start()
    gate = _Gate(tick=60)
    results: list[EpisodeResult] = []

    def run() -> None:
        context = build_context(config, build_cell)
        results.append(run_tree(create_root(config), context, tmp_path, observers=[gate, server]))

    runner = threading.Thread(target=run)
    runner.start()
    bound_ms = LIVE_BOUND_S * 1e3
    try:
        assert gate.reached.wait(LIVE_BOUND_S)
        page.goto(server.url, timeout=bound_ms)
        page.wait_for_function(
            "window.btViewer && window.btViewer.snapshots.length > 0", timeout=bound_ms
        )
        page.wait_for_function(
            "(tick) => window.btViewer.snapshots.at(-1).tick === tick",
            arg=gate.logged_tick,
            timeout=bound_ms,
        )
        page.wait_for_function(
            "(tick) => document.getElementById('bt-tick').textContent === 'tick ' + tick",
            arg=gate.logged_tick,
            timeout=bound_ms,
        )
        assert page.inner_text("#bt-live") == "live"
        held = page.evaluate("window.btViewer.snapshots.length")
        # The reader collapses the branch the run is in; it stays so while lines stream in.
        shown = page.evaluate("window.btViewer.snapshots.at(-1)")
        work = next(i for i, n in shown["behaviours"].items() if n["name"] == "Work")
        _wait_drawn(page, len(collapse_tree(shown).shown))
        page.mouse.click(*_centre(_labels(page)[work]))
        page.wait_for_function("(id) => window.btViewer.choices[id] === false", arg=work)
    finally:
        gate.release.set()
        runner.join(LIVE_BOUND_S)
    assert results, "the run did not finish"
    # The server ended only once the page had every line: it shows the end of the run.
    page.wait_for_function("window.btViewer.finished", timeout=bound_ms)
    snaps = read_log(tmp_path / "ticks.jsonl")
    assert len(snaps) > held
    assert json.loads(page.evaluate("JSON.stringify(window.btViewer.snapshots)")) == snaps
    assert page.inner_text("#bt-live") == "run finished"
    assert page.evaluate("window.btViewer.choices") == {work: False}
    _check_tick(page, snaps[-1], {work: False})
    page.wait_for_function(
        "document.getElementById('bt-overview').naturalWidth > 0", timeout=bound_ms
    )
    # The server ended with the run.
    with pytest.raises(OSError):
        import urllib.request

        urllib.request.urlopen(server.url, timeout=60)
