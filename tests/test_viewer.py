"""The viewer in a real browser: the replay page of a run, and the live page during one."""

from __future__ import annotations

import json
import os
import shutil
import threading
from pathlib import Path
from typing import Any

import pytest
from browser import NODE_STATES, browser_context, page  # noqa: F401 - pytest fixtures
from episodes import WrongYawRun
from three_holes import three_holes_config

from bt_insert.cli import main
from bt_insert.factory import build_cell
from bt_insert.runner import EpisodeResult, RunningEpisode, build_context, run_tree
from bt_insert.status import read_log, select_tick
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


def _check_tick(tab: Any, snap: dict[str, Any]) -> None:
    shown = tab.evaluate(f"window.btViewer.showTick({snap['tick']})")
    assert tab.evaluate(f"window.btViewer.snapshots[{shown}].tick") == snap["tick"]
    tab.wait_for_function(
        "(n) => document.querySelectorAll('.html-element').length === n",
        arg=len(snap["behaviours"]),
        timeout=WAIT_MS,
    )
    drawn = {node["id"]: node for node in tab.evaluate(NODE_STATES)}
    assert set(drawn) == set(snap["behaviours"])
    for node_id, node in snap["behaviours"].items():
        assert drawn[node_id]["name"] == node["name"]
        assert drawn[node_id]["status"] == node["status"], (snap["tick"], node["name"])
    assert tab.inner_text("#bt-tick") == f"tick {snap['tick']}"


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
    attempt_tick = next(
        s["tick"]
        for s in snaps
        if any(
            n["name"].startswith("Spiral") and n["status"] == "RUNNING"
            for n in s["behaviours"].values()
        )
    )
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
    root = {"id": "root", "status": "RUNNING", "name": BREAKOUT, "children": [ident]}
    root["data"] = {"Type": "Sequence"}
    board = {
        "behaviours": {ident: {PWN.format("board key"): "w"}},
        "data": {PWN.format("board key"): PWN.format("board value")},
    }
    activity = [
        '<span style="color:cyan;">key</span>: WRITE',
        PWN.format("activity") + '<span style="color:red;" onclick="x">shown</span>',
    ]
    line = {"tick": 1, "time_s": 0.5, "root": "root", "behaviours": {"root": root, ident: child}}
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
    page.wait_for_function(
        "document.querySelectorAll('.html-element').length === 2", timeout=WAIT_MS
    )
    # Nothing was parsed as markup: no element came out of a log string, no script ran.
    assert page.evaluate("window.pwned") is None
    assert page.evaluate("document.querySelectorAll('body img:not(#bt-overview)').length") == 0
    assert page.evaluate("document.scripts.length") == 10  # the page's own
    # Every string shows as the text it is, where the page and py_trees_js put it.
    names = {node["name"] for node in page.evaluate(NODE_STATES)}
    assert names == {BREAKOUT, PWN.format("name")}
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
    _check_tick(page, snaps[-1])
    page.wait_for_function(
        "document.getElementById('bt-overview').naturalWidth > 0", timeout=bound_ms
    )
    # The server ended with the run.
    with pytest.raises(OSError):
        import urllib.request

        urllib.request.urlopen(server.url, timeout=60)
