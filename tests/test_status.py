"""Status to file: snapshots, the keyframe-plus-delta tick log, renders, replay."""

from __future__ import annotations

import copy
import importlib
import itertools
import json
import sys
from pathlib import Path
from typing import Any

import py_trees
import pydot
import pytest
from episodes import FirstTimeRun

from bt_insert.cli import main
from bt_insert.errors import InputError
from bt_insert.status import (
    STATUS_COLOURS,
    TYPE_COLOURS,
    TickLog,
    apply_delta,
    collapse_tree,
    dot_graph,
    encode_delta,
    iter_log,
    read_log,
    render_log,
    render_snapshot,
    select_tick,
    snapshot,
)

KEY = "/insert/contact_height_mm"


class _Writer(py_trees.behaviour.Behaviour):
    """Runs for one tick, then writes the blackboard and succeeds."""

    def __init__(self) -> None:
        super().__init__("Writer")
        self.board = self.attach_blackboard_client(name="Writer", namespace="/insert")
        self.board.register_key("contact_height_mm", access=py_trees.common.Access.WRITE)
        self.ticks = 0

    def update(self) -> py_trees.common.Status:
        self.ticks += 1
        if self.ticks < 2:
            return py_trees.common.Status.RUNNING
        if self.ticks == 2:
            self.board.contact_height_mm = 2.0
        return py_trees.common.Status.SUCCESS


def _tree() -> py_trees.trees.BehaviourTree:
    root = py_trees.composites.Sequence(
        "Root",
        memory=True,
        children=[
            py_trees.behaviours.Success("First Step"),
            py_trees.composites.Parallel(
                "Both",
                policy=py_trees.common.ParallelPolicy.SuccessOnAll(),
                children=[
                    _Writer(),
                    py_trees.behaviours.TickCounter(
                        name="Counting Step",
                        duration=3,
                        completion_status=py_trees.common.Status.FAILURE,
                    ),
                ],
            ),
        ],
    )
    return py_trees.trees.BehaviourTree(root)


def _run(tmp_path: Path, keyframe_every: int = 2) -> tuple[py_trees.trees.BehaviourTree, TickLog]:
    tree = _tree()
    py_trees.blackboard.Blackboard.set(KEY, 1.0)
    log = TickLog(
        tmp_path / "ticks.jsonl",
        lambda: float(tree.count) * 0.035,
        [KEY],
        keyframe_every=keyframe_every,
    )
    log.attach(tree)
    tree.setup()
    while tree.root.status != py_trees.common.Status.FAILURE:
        tree.tick()
    log.write(tree, force=True)
    log.close()
    return tree, log


def test_snapshot_has_the_py_trees_js_fields(tmp_path: Path) -> None:
    _, log = _run(tmp_path)
    snaps = read_log(tmp_path / "ticks.jsonl")
    assert len(snaps) == log.lines
    for snap in snaps:
        assert set(snap) >= {"timestamp", "behaviours", "visited_path", "blackboard", "activity"}
        for node in snap["behaviours"].values():
            assert set(node) >= {"id", "status", "name", "colour", "children", "data", "details"}
    last = snaps[-1]
    by_name = {node["name"]: node for node in last["behaviours"].values()}
    # Colour by type (py_trees_js convention), the status carried separately.
    assert by_name["Root"]["colour"] == TYPE_COLOURS["Sequence"]
    assert by_name["Both"]["colour"] == TYPE_COLOURS["Parallel"]
    assert by_name["Counting Step"]["colour"] == TYPE_COLOURS["Behaviour"]
    assert by_name["Both"]["details"].startswith("SuccessOnAll")
    assert by_name["Root"]["details"].startswith("with memory")
    assert last["behaviours"][last["root"]]["status"] == "FAILURE"
    # Which behaviour has which key access.
    writer = by_name["Writer"]["id"]
    assert last["blackboard"]["behaviours"] == {writer: {KEY: "WRITE"}}
    assert last["blackboard"]["data"][KEY] == "2"
    writes = [s for s in snaps if any("WRITE" in item for item in s["activity"])]
    assert len(writes) == 1 and KEY in writes[0]["blackboard_changed"]
    assert KEY in writes[0]["activity"][0] and "Writer" in writes[0]["activity"][0]


def test_visited_path_holds_only_the_behaviours_ticked(tmp_path: Path) -> None:
    _run(tmp_path)
    snaps = read_log(tmp_path / "ticks.jsonl")
    names = {i: n["name"] for i, n in snaps[0]["behaviours"].items()}
    # Tick 1: the memory sequence ticks First Step, then the parallel and both its children.
    assert {names[i] for i in snaps[0]["visited_path"]} == set(names.values())
    # Later ticks resume at the parallel: First Step (SUCCESS, not INVALID) is not visited.
    later = select_tick(snaps, 2)
    visited = {names[i] for i in later["visited_path"]}
    assert "First Step" not in visited and {"Root", "Both", "Counting Step"} <= visited
    # The final keyframe is written after the last tick, in the same tick.
    assert snaps[-1]["tick"] == snaps[-2]["tick"]


def test_keyframes_every_n_ticks_and_at_the_end(tmp_path: Path) -> None:
    _, log = _run(tmp_path, keyframe_every=2)
    lines = [json.loads(line) for line in (tmp_path / "ticks.jsonl").read_text().splitlines()]
    kinds = ["delta" if line.get("delta") else "key" for line in lines]
    assert kinds[0] == "key" and kinds[-1] == "key" and "delta" in kinds
    assert log.keyframes == kinds.count("key")
    ticks = [line["tick"] for line, kind in zip(lines, kinds, strict=True) if kind == "key"]
    assert all(b - a <= 2 or b == lines[-1]["tick"] for a, b in itertools.pairwise(ticks))


def _snapshot_pair(
    previous: dict[str, Any], current: dict[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    return previous, apply_delta(previous, json.loads(json.dumps(encode_delta(previous, current))))


def test_a_delta_carries_structure_changes_and_unset_keys() -> None:
    tree = _tree()
    root = tree.root
    before = snapshot(root, tick=1, time_s=0.0, blackboard={KEY: "1", "/insert/x": "2"})
    root.children[1].remove_child(root.children[1].children[0])
    root.add_child(py_trees.behaviours.Running("Added"))
    root.children[0].feedback_message = "changed"
    after = snapshot(root, tick=2, time_s=0.1, blackboard={KEY: "3"}, changed_keys=[KEY])
    after["behaviours"][str(root.id)]["extra"] = "a field the writer never had"
    _, rebuilt = _snapshot_pair(before, after)
    assert rebuilt == after


def test_entries_kept_between_lines_equal_entries_built_afresh(tmp_path: Path) -> None:
    tree = _tree()
    first, parallel = tree.root.children
    py_trees.blackboard.Blackboard.set(KEY, 1.0)
    log = TickLog(tmp_path / "ticks.jsonl", lambda: float(tree.count), [KEY], keyframe_every=50)
    pairs: list[tuple[dict[str, Any], dict[str, Any]]] = []
    accesses: list[tuple[dict[str, Any], dict[str, Any]]] = []

    def compare(_line: str, snap: dict[str, Any]) -> None:
        afresh = snapshot(tree.root, tick=0, time_s=0.0)
        pairs.append((snap["behaviours"], afresh["behaviours"]))
        accesses.append((snap["blackboard"]["behaviours"], afresh["blackboard"]["behaviours"]))

    log.subscribe(compare)
    log.attach(tree)
    tree.setup()
    tree.tick()
    tree.tick()
    # Changes no tick makes: a feedback message and a name edited on a behaviour the memory
    # sequence no longer visits, a child added, a composite's children emptied.
    first.feedback_message = "edited between ticks"
    tree.tick()
    first.name = "First Step Renamed"
    parallel.add_child(py_trees.behaviours.Running("Added"))
    # The key access map follows a key registered and a client attached between ticks.
    writer = parallel.children[0]
    writer.board.register_key("x", access=py_trees.common.Access.READ)
    tree.tick()
    reader = first.attach_blackboard_client(name="Reader", namespace="/insert")
    reader.register_key("y", access=py_trees.common.Access.EXCLUSIVE_WRITE)
    tree.tick()
    writer.board.unregister_key("x")
    tree.tick()
    extra = py_trees.composites.Selector("Empty", memory=False)
    tree.root.add_child(extra)
    tree.tick()
    extra.feedback_message = "a composite's details change with its feedback"
    tree.tick()
    parallel.policy = py_trees.common.ParallelPolicy.SuccessOnOne()  # its details alone
    log.write(tree, force=True)
    log.close()
    assert len(pairs) >= 5
    for kept, afresh in pairs:
        assert kept == afresh
    for kept, afresh in accesses:
        assert kept == afresh
    assert len({json.dumps(kept) for kept, _ in accesses}) == 4
    # An unchanged behaviour keeps its entry object from one line to the next.
    counter = next(i for i, e in pairs[-1][0].items() if e["name"] == "Counting Step")
    assert pairs[-1][0][counter] is pairs[-2][0][counter]
    rebuilt = read_log(tmp_path / "ticks.jsonl")
    assert [snap["behaviours"] for snap in rebuilt] == [kept for kept, _ in pairs]


def test_an_episode_log_rebuilds_every_tick_exactly_and_is_twenty_times_smaller(
    first_time_run: FirstTimeRun,
) -> None:
    captured = first_time_run.snapshots
    log = first_time_run.out / "ticks.jsonl"
    rebuilt = read_log(log)
    assert len(rebuilt) == len(captured) > 100
    for full, again in zip(captured, rebuilt, strict=True):
        assert again == full, f"tick {full['tick']} differs"
    # Against the same log with every line a full snapshot (the old format).
    full_bytes = sum(len(json.dumps(s, separators=(",", ":"))) + 1 for s in captured)
    delta_bytes = log.stat().st_size
    assert full_bytes / delta_bytes >= 20, (full_bytes, delta_bytes)


def test_render_fills_by_status_and_outlines_by_type(tmp_path: Path) -> None:
    tree, log = _run(tmp_path)
    assert log.last is not None
    files = render_snapshot(log.last, tmp_path / "r")
    dot = files["dot"].read_text()
    svg = files["svg"].read_text()
    for node in tree.root.iterate():
        assert node.name in svg
        assert STATUS_COLOURS[node.status.value] in dot
    assert TYPE_COLOURS["Parallel"] in dot
    text = files["txt"].read_text()
    assert "Counting Step [\u2715]" in text and "First Step [\u2713]" in text
    assert "\x1b[" not in text
    assert files["png"].read_bytes().startswith(b"\x89PNG")


FOLDING_TREE = """
import py_trees
from py_trees.behaviours import Success, TickCounter
from py_trees.common import Status
from py_trees.composites import Sequence


def create_root(config=None):
    # Prepare finishes on the first tick; Work runs for WORK_TICKS; then Finish.
    return Sequence("Root", memory=True, children=[
        Sequence("Prepare", memory=True, children=[Success("Clean"), Success("Align")]),
        Sequence("Work", memory=True, children=[
            TickCounter(name="Wait", duration=WORK_TICKS, completion_status=Status.SUCCESS)
        ]),
        Sequence("Finish", memory=True, children=[Success("Release")]),
    ])
"""
"""A tree module (also run as a user's ``--tree``) with finished, running and unstarted
subtrees."""


def _folding_module(folder: Path, work_ticks: int) -> str:
    (folder / "folding_tree.py").write_text(FOLDING_TREE.replace("WORK_TICKS", str(work_ticks)))
    return "folding_tree"


def _dot_nodes(graph: pydot.Dot) -> dict[str, dict[str, str]]:
    """The nodes of a dot graph (by unquoted name) with their attributes, not the defaults."""
    return {
        node.get_name().strip('"'): node.get_attributes()
        for node in graph.get_nodes()
        if node.get_name() not in ("node", "edge")
    }


def _dot_edges(graph: pydot.Dot) -> set[tuple[str, str]]:
    return {(e.get_source().strip('"'), e.get_destination().strip('"')) for e in graph.get_edges()}


def test_visited_only_draws_the_visited_branches_and_collapses_the_rest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(sys, "path", [str(tmp_path), *sys.path])
    module = importlib.import_module(_folding_module(tmp_path, work_ticks=10))
    tree = py_trees.trees.BehaviourTree(module.create_root())
    log = TickLog(tmp_path / "ticks.jsonl", lambda: 0.0, [])
    log.attach(tree)
    tree.tick()
    tree.tick()  # Prepare finished on tick 1, Work runs, Finish has not started
    log.close()
    snap = log.last
    assert snap is not None and snap["tick"] == 2
    ids = {node.name: str(node.id) for node in tree.root.iterate()}
    names = {node_id: name for name, node_id in ids.items()}
    view = collapse_tree(snap)
    assert [names[i] for i in view.shown] == ["Root", "Prepare", "Work", "Wait", "Finish"]
    assert view.collapsed == {ids["Prepare"]: 2, ids["Finish"]: 1}
    # A reader's choice overrides the rule, both ways.
    opened = collapse_tree(snap, {ids["Prepare"]: True, ids["Work"]: False})
    assert [names[i] for i in opened.shown] == [
        "Root",
        "Prepare",
        "Clean",
        "Align",
        "Work",
        "Finish",
    ]
    assert opened.collapsed == {ids["Work"]: 1, ids["Finish"]: 1}

    graph = dot_graph(snap, visited_only=True)
    nodes = _dot_nodes(graph)
    assert set(nodes) == set(view.shown)
    assert _dot_edges(graph) == {
        (ids["Root"], ids["Prepare"]),
        (ids["Root"], ids["Work"]),
        (ids["Work"], ids["Wait"]),
        (ids["Root"], ids["Finish"]),
    }
    prepare, finish = nodes[ids["Prepare"]], nodes[ids["Finish"]]
    assert prepare["peripheries"] == finish["peripheries"] == "2"
    assert prepare["fillcolor"] == STATUS_COLOURS["SUCCESS"]
    assert "+2 collapsed, SUCCESS" in prepare["label"]
    assert finish["fillcolor"] == STATUS_COLOURS["INVALID"]
    assert "+1 collapsed, INVALID" in finish["label"]
    assert {nodes[ids[n]]["peripheries"] for n in ("Root", "Work", "Wait")} == {"1"}
    # The full render still draws every behaviour; the text tree stays whole either way.
    assert set(_dot_nodes(dot_graph(snap))) == set(ids.values())
    files = render_snapshot(snap, tmp_path / "r", visited_only=True)
    assert files["dot"].read_text() == graph.to_string()
    assert files["png"].read_bytes().startswith(b"\x89PNG")
    assert all(name in files["txt"].read_text() for name in ids)


def test_run_and_render_draw_only_the_visited_branches_when_asked(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(sys, "path", list(sys.path))
    monkeypatch.chdir(tmp_path)
    module = _folding_module(tmp_path, work_ticks=2)
    out = tmp_path / "out"
    args = ["run", "--quiet", "--tree", f"{module}:create_root", "--out", str(out)]
    code = main([*args, "--visited-only", "--render", "every", "1"])
    assert code == 1, capsys.readouterr()  # ran, not inserted
    snaps = read_log(out / "ticks.jsonl")
    final = snaps[-1]
    names = {node_id: node["name"] for node_id, node in final["behaviours"].items()}
    # tree.dot is the collapsed render of the last tick: Work ran to its end, then Finish,
    # so Prepare alone is collapsed.
    graph = dot_graph(final, visited_only=True)
    assert (out / "tree.dot").read_text() == graph.to_string()
    nodes = _dot_nodes(graph)
    assert sorted(names[i] for i in nodes) == [
        "Finish",
        "Prepare",
        "Release",
        "Root",
        "Wait",
        "Work",
    ]
    assert [names[i] for i, attrs in nodes.items() if attrs["peripheries"] == "2"] == ["Prepare"]
    assert all(name in (out / "tree.txt").read_text() for name in names.values())
    # So is each periodic render of its tick.
    periodic = (out / "snapshots" / "tick_000001.dot").read_text()
    assert periodic == dot_graph(select_tick(snaps, 1), visited_only=True).to_string()
    # bt-insert render replays any tick the same way; without the option it draws all.
    log = str(out / "ticks.jsonl")
    assert main(["render", log, "--tick", "1", "--visited-only", "--out", str(tmp_path / "r")]) == 0
    first = tmp_path / "r" / f"tick_{snaps[0]['tick']}.dot"
    assert first.read_text() == dot_graph(snaps[0], visited_only=True).to_string()
    assert main(["render", log, "--out", str(tmp_path / "all")]) == 0
    full = (tmp_path / "all" / f"tick_{final['tick']}.dot").read_text()
    assert full == dot_graph(final).to_string() and full != graph.to_string()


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
    node = {"id": "1", "status": "RUNNING", "name": "Root", "children": [], "data": {}}
    path.write_text(
        json.dumps({"behaviours": {"1": node}, "root": "1", "tick": 1}) + "\nnot json\n"
    )
    with pytest.raises(InputError, match=r"ticks\.jsonl:2: not JSON"):
        read_log(path)
    path.write_text('{"delta": 1, "tick": 1}\n')
    with pytest.raises(InputError, match=r"ticks\.jsonl:1: a delta line before the first"):
        read_log(path)
    with pytest.raises(InputError, match="cannot read"):
        read_log(tmp_path / "missing.jsonl")


def test_unchanged_ticks_are_not_logged(tmp_path: Path) -> None:
    tree = py_trees.trees.BehaviourTree(py_trees.behaviours.Running("Waiting"))
    log = TickLog(tmp_path / "ticks.jsonl", lambda: 0.0, [])
    log.attach(tree)
    for _ in range(5):
        tree.tick()
    assert log.lines == 1
    py_trees.blackboard.Blackboard.set("/insert/inserted", True)
    log2 = TickLog(tmp_path / "t2.jsonl", lambda: 0.0, ["/insert/inserted"])
    assert log2.write(tree, force=False) and not log2.write(tree, force=False)
    py_trees.blackboard.Blackboard.set("/insert/inserted", False)
    assert log2.write(tree, force=False)


def test_a_value_changed_in_place_through_a_writer_is_summarised_again(tmp_path: Path) -> None:
    """Only touched keys are summarised anew each tick: written, accessed by a client that
    may write (py_trees' ACCESSED), or holding another object than before."""
    key = "/insert/hole_ranking"
    writer = py_trees.blackboard.Client(name="Ranker", namespace="/insert")
    writer.register_key("hole_ranking", access=py_trees.common.Access.WRITE)
    writer.hole_ranking = [2, 0]
    tree = py_trees.trees.BehaviourTree(py_trees.behaviours.Running("Waiting"))
    log = TickLog(tmp_path / "ticks.jsonl", lambda: 0.0, [key])
    log.attach(tree)
    tree.tick()
    assert log.last is not None and log.last["blackboard"]["data"][key] == "list[2]: 2, 0"
    writer.hole_ranking.append(1)  # an in-place change: the client's read is ACCESSED
    tree.tick()
    assert log.last["blackboard"]["data"][key] == "list[3]: 2, 0, 1"
    py_trees.blackboard.Blackboard.set(key, [4])  # past the clients: another object
    tree.tick()
    assert log.last["blackboard"]["data"][key] == "list[1]: 4"
    log.close()
    texts = [snap["blackboard"]["data"][key] for snap in read_log(tmp_path / "ticks.jsonl")]
    assert texts == ["list[2]: 2, 0", "list[3]: 2, 0, 1", "list[1]: 4"]


def test_snapshots_read_share_nothing(tmp_path: Path) -> None:
    _run(tmp_path, keyframe_every=100)
    expected = read_log(tmp_path / "ticks.jsonl")
    seen = []
    for snap in iter_log(tmp_path / "ticks.jsonl"):
        seen.append(copy.deepcopy(snap))
        for entry in snap["behaviours"].values():  # a reader scribbling on what it got
            entry["data"]["Feedback"] = "scribbled"
            entry["children"].append("x")
        snap["blackboard"]["data"].clear()
        snap["visited_path"].append("x")
    assert seen == expected


def test_a_hostile_colour_or_name_never_reaches_dot_unescaped(tmp_path: Path) -> None:
    node = {
        "id": 'a"b',
        "status": "RUNNING",
        "name": 'Step"]; injected [shape=box',
        "colour": '#fff" URL="http://x" x="',
        "children": [],
        "data": {"Type": "Behaviour", "Feedback": "trailing backslash \\"},
    }
    snap = {"behaviours": {'a"b': node}, "root": 'a"b', "tick": 1}
    source = dot_graph(snap).to_string()
    assert "URL" not in source and '#fff"' not in source
    assert STATUS_COLOURS["RUNNING"] in source
    assert "injected [" not in source.replace('\\"]; injected [', "")
    files = render_snapshot(snap, tmp_path)
    assert "injected" in files["svg"].read_text()  # drawn as the label text it is


def test_dot_is_killed_after_its_timeout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import os

    import bt_insert.status.render

    # A dot that never finishes: it notes its process id, then sleeps in that same process.
    slow = tmp_path / "dot"
    pid_file = tmp_path / "dot.pid"
    slow.write_text(f"#!/bin/sh\necho $$ > {pid_file}\nexec sleep 600\n")
    slow.chmod(0o755)
    monkeypatch.setattr(bt_insert.status.render.shutil, "which", lambda name: str(slow))
    monkeypatch.setattr(bt_insert.status.render, "DOT_TIMEOUT_S", 0.5)
    tree, _ = _run(tmp_path)
    with pytest.raises(InputError, match="took longer than"):
        render_snapshot(snapshot(tree.root, tick=1, time_s=0.0), tmp_path / "r")
    # Killed and reaped before the error was raised, not left sleeping.
    if pid_file.is_file():  # absent if it was killed before its first line
        with pytest.raises(ProcessLookupError):
            os.kill(int(pid_file.read_text()), 0)
    assert (tmp_path / "r" / "tree.dot").is_file() and (tmp_path / "r" / "tree.txt").is_file()
