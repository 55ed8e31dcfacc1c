"""Status to file: JSONL tick log, snapshot shape, status-coloured renders, replay."""

from __future__ import annotations

import json
from pathlib import Path

import py_trees
import pytest

from bt_insert.errors import InputError
from bt_insert.status import (
    STATUS_COLOURS,
    TickLog,
    read_log,
    render_log,
    render_snapshot,
    select_tick,
    snapshot,
)


def _tree() -> py_trees.trees.BehaviourTree:
    root = py_trees.composites.Sequence(
        "Root",
        memory=True,
        children=[
            py_trees.behaviours.Success("First Step"),
            py_trees.behaviours.TickCounter(
                name="Counting Step", duration=3, completion_status=py_trees.common.Status.FAILURE
            ),
        ],
    )
    return py_trees.trees.BehaviourTree(root)


def _run(tmp_path: Path) -> tuple[py_trees.trees.BehaviourTree, TickLog]:
    tree = _tree()
    storage = py_trees.blackboard.Blackboard
    storage.set("/insert/contact_height_mm", 1.0)
    log = TickLog(
        tmp_path / "ticks.jsonl", lambda: float(tree.count) * 0.035, ["/insert/contact_height_mm"]
    )
    tree.add_post_tick_handler(log.record)
    tree.setup()
    while tree.root.status != py_trees.common.Status.FAILURE:
        tree.tick()
        storage.set("/insert/contact_height_mm", 1.0 if tree.count < 3 else 2.0)
    log.write(tree, force=True)
    log.close()
    return tree, log


def test_log_has_one_line_per_changed_tick_in_py_trees_js_shape(tmp_path: Path) -> None:
    _, log = _run(tmp_path)
    lines = (tmp_path / "ticks.jsonl").read_text().splitlines()
    snaps = [json.loads(line) for line in lines]
    assert len(snaps) == log.lines
    for snap in snaps:
        assert set(snap) >= {
            "timestamp",
            "behaviours",
            "visited_path",
            "blackboard",
            "tick",
            "time_s",
        }
        for node in snap["behaviours"].values():
            assert set(node) >= {"id", "status", "name", "colour", "children", "data"}
    last = snaps[-1]
    assert last["behaviours"][last["root"]]["status"] == "FAILURE"
    assert last["blackboard"]["data"]["/insert/contact_height_mm"] == "2"
    assert any("/insert/contact_height_mm" in s["blackboard_changed"] for s in snaps[1:])


def test_render_holds_every_behaviour_with_its_status(tmp_path: Path) -> None:
    tree, _ = _run(tmp_path)
    snap = snapshot(tree.root, tick=tree.count, time_s=0.0)
    files = render_snapshot(snap, tmp_path / "r")
    dot = files["dot"].read_text()
    svg = files["svg"].read_text()
    for node in tree.root.iterate():
        assert node.name in svg
        assert STATUS_COLOURS[node.status.value] in dot
    text = files["txt"].read_text()
    assert "Counting Step [\u2715]" in text and "First Step [\u2713]" in text
    assert "\x1b[" not in text
    assert files["png"].read_bytes().startswith(b"\x89PNG")


def test_replay_a_tick_from_the_log(tmp_path: Path) -> None:
    _run(tmp_path)
    snaps = read_log(tmp_path / "ticks.jsonl")
    assert select_tick(snaps, 2)["tick"] <= 2
    files = render_log(tmp_path / "ticks.jsonl", 2, tmp_path / "replay")
    assert "RUNNING" in files["dot"].read_text() or "SUCCESS" in files["dot"].read_text()
    with pytest.raises(InputError, match="before the first logged tick"):
        select_tick(snaps, -1)


def test_bad_log_names_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "ticks.jsonl"
    path.write_text('{"behaviours": {}, "root": "1", "tick": 1}\nnot json\n')
    with pytest.raises(InputError, match=r"ticks\.jsonl:2: not JSON"):
        read_log(path)
    with pytest.raises(InputError, match="cannot read"):
        read_log(tmp_path / "missing.jsonl")


def test_unchanged_ticks_are_not_logged(tmp_path: Path) -> None:
    tree = py_trees.trees.BehaviourTree(py_trees.behaviours.Running("Waiting"))
    log = TickLog(tmp_path / "ticks.jsonl", lambda: 0.0, [])
    tree.add_post_tick_handler(log.record)
    for _ in range(5):
        tree.tick()
    assert log.lines == 1
    py_trees.blackboard.Blackboard.set("/insert/inserted", True)
    log2 = TickLog(tmp_path / "t2.jsonl", lambda: 0.0, ["/insert/inserted"])
    assert log2.write(tree, force=False) and not log2.write(tree, force=False)
    py_trees.blackboard.Blackboard.set("/insert/inserted", False)
    assert log2.write(tree, force=False)
