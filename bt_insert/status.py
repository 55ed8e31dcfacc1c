"""Tree status to files: snapshots, the JSONL tick log, and status-coloured renders.

A snapshot follows the py_trees_js shape::

    {"timestamp": ..., "behaviours": {id: {id, status, name, colour, children, data}},
     "visited_path": [...], "blackboard": {"behaviours": {}, "data": {key: text}}}

plus ``tick``, ``time_s`` (clock time: virtual in simulation) and ``blackboard_changed``
(the keys whose values changed since the previous logged line). Renders (dot, svg, png,
unicode text) are drawn from a snapshot, so the final tree and any tick of a log replay
through the same code (``bt-insert render LOG --tick K``).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import py_trees
import pydot

from bt_insert.errors import InputError

STATUS_COLOURS = {
    "SUCCESS": "#5cb85c",
    "FAILURE": "#d9534f",
    "RUNNING": "#5bc0de",
    "INVALID": "#e7e7e7",
}
STATUS_SYMBOLS = {"SUCCESS": "\u2713", "FAILURE": "\u2715", "RUNNING": "*", "INVALID": "-"}
_SUMMARY_LIMIT = 240


def summarise(value: Any) -> str:
    """Short, JSON-safe text for a blackboard value.

    Arrays become their shape and dtype, dataclasses show only their scalar fields, so
    images and masks never reach the log and a summary stays cheap to compute every tick.

    Args:
        value: Any value stored on the blackboard.

    Returns:
        At most a few hundred characters describing it.
    """
    return _summary(value, depth=0)[:_SUMMARY_LIMIT]


def _summary(value: Any, depth: int) -> str:
    if value is None or isinstance(value, bool | int | str):
        return repr(value)
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, np.ndarray):
        if value.size <= 6:
            return np.array2string(value, precision=3, separator=", ")
        return f"ndarray{value.shape} {value.dtype}"
    if depth >= 2:
        return type(value).__name__
    if isinstance(value, list | tuple):
        head = ", ".join(_summary(v, depth + 1) for v in value[:4])
        more = ", ..." if len(value) > 4 else ""
        return f"{type(value).__name__}[{len(value)}]: {head}{more}"
    if isinstance(value, dict):
        inner = ", ".join(f"{k}: {_summary(v, depth + 1)}" for k, v in list(value.items())[:4])
        return "{" + inner + "}"
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        scalars = []
        for item in dataclasses.fields(value):
            field_value = getattr(value, item.name)
            if field_value is None or isinstance(field_value, bool | int | float | str):
                scalars.append(f"{item.name}={_summary(field_value, depth + 1)}")
        return f"{type(value).__name__}({', '.join(scalars)})"
    return type(value).__name__


def _kind(behaviour: py_trees.behaviour.Behaviour) -> str:
    if isinstance(behaviour, py_trees.composites.Selector):
        return "Selector (memory)" if behaviour.memory else "Selector"
    if isinstance(behaviour, py_trees.composites.Sequence):
        return "Sequence (memory)" if behaviour.memory else "Sequence"
    if isinstance(behaviour, py_trees.composites.Parallel):
        return "Parallel"
    if isinstance(behaviour, py_trees.decorators.Decorator):
        return "Decorator"
    return "Behaviour"


def snapshot(
    root: py_trees.behaviour.Behaviour,
    *,
    tick: int,
    time_s: float,
    visited: Iterable[str] = (),
    blackboard: Mapping[str, str] | None = None,
    changed_keys: Iterable[str] = (),
) -> dict[str, Any]:
    """Captures the tree's state as a py_trees_js snapshot.

    Args:
        root: Root of the tree.
        tick: Tick count.
        time_s: Clock time in seconds.
        visited: Ids of the behaviours visited in this tick, in order.
        blackboard: Key to summary text (see :func:`summarise`) of the entries to include.
        changed_keys: Keys whose values changed since the previous logged snapshot.

    Returns:
        The snapshot dictionary (JSON-serialisable).
    """
    behaviours: dict[str, Any] = {}
    for node in root.iterate():
        status = node.status.value
        behaviours[str(node.id)] = {
            "id": str(node.id),
            "status": status,
            "name": node.name,
            "colour": STATUS_COLOURS[status],
            "children": [str(child.id) for child in node.children],
            "data": {"Type": _kind(node), "Feedback": node.feedback_message},
        }
    return {
        "timestamp": time.time(),
        "tick": tick,
        "time_s": time_s,
        "root": str(root.id),
        "behaviours": behaviours,
        "visited_path": list(visited),
        "blackboard": {
            "behaviours": {},
            "data": dict(blackboard or {}),
        },
        "blackboard_changed": sorted(changed_keys),
    }


class TickLog:
    """Writes one JSONL line per tick in which anything changed.

    Use as a post-tick handler: ``tree.add_post_tick_handler(log.record)``.

    Args:
        path: Output file (created, truncated).
        clock_now: Callable returning the clock time in seconds.
        blackboard_keys: Absolute blackboard keys to log.
    """

    def __init__(self, path: Path, clock_now: Any, blackboard_keys: Iterable[str]) -> None:
        self.path = path
        self._clock_now = clock_now
        self._keys = list(blackboard_keys)
        self._file: TextIO = path.open("w", encoding="utf-8")
        self._previous: dict[str, tuple[str, str]] = {}
        self._previous_board: dict[str, str] = {}
        self.lines = 0
        self.last: dict[str, Any] | None = None

    def _board(self) -> dict[str, Any]:
        storage = py_trees.blackboard.Blackboard.storage
        return {key: storage[key] for key in self._keys if key in storage}

    def record(self, tree: py_trees.trees.BehaviourTree) -> None:
        """Post-tick handler: logs the tree if any status, feedback or blackboard value changed.

        Args:
            tree: The ticking tree.
        """
        self.write(tree, force=False)

    def write(self, tree: py_trees.trees.BehaviourTree, force: bool) -> bool:
        """Logs the tree.

        Args:
            tree: The tree.
            force: Log even when nothing changed (used for the final line).

        Returns:
            True when a line was written.
        """
        root = tree.root
        state = {str(n.id): (n.status.value, n.feedback_message) for n in root.iterate()}
        texts = {k: summarise(v) for k, v in self._board().items()}
        changed = [k for k, t in texts.items() if self._previous_board.get(k) != t]
        if not force and state == self._previous and not changed:
            return False
        visited = [str(n.id) for n in root.iterate() if n.status != py_trees.common.Status.INVALID]
        snap = snapshot(
            root,
            tick=tree.count,
            time_s=float(self._clock_now()),
            visited=visited,
            blackboard=texts,
            changed_keys=changed,
        )
        self._file.write(json.dumps(snap) + "\n")
        self._file.flush()
        self._previous = state
        self._previous_board = texts
        self.lines += 1
        self.last = snap
        return True

    def close(self) -> None:
        """Closes the file."""
        self._file.close()


def read_log(path: Path) -> list[dict[str, Any]]:
    """Reads a JSONL tick log.

    Args:
        path: The ``ticks.jsonl`` file.

    Returns:
        The snapshots in order.

    Raises:
        InputError: If the file is missing or a line does not parse (file and line named).
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as error:
        raise InputError(f"{path}: cannot read: {error.strerror or error}") from None
    snaps = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            snap = json.loads(line)
        except json.JSONDecodeError as error:
            raise InputError(f"{path}:{number}: not JSON: {error.msg}") from None
        if not isinstance(snap, dict) or "behaviours" not in snap or "root" not in snap:
            raise InputError(f"{path}:{number}: not a tree snapshot (no 'behaviours'/'root')")
        snaps.append(snap)
    if not snaps:
        raise InputError(f"{path}: empty log")
    return snaps


def select_tick(snaps: list[dict[str, Any]], tick: int | None) -> dict[str, Any]:
    """The snapshot in force at ``tick``: the last logged line at or before it.

    Args:
        snaps: Snapshots from :func:`read_log`.
        tick: Tick number; None selects the last line.

    Returns:
        The snapshot.

    Raises:
        InputError: If the tick is before the first logged line.
    """
    if tick is None:
        return snaps[-1]
    chosen = None
    for snap in snaps:
        if snap["tick"] <= tick:
            chosen = snap
    if chosen is None:
        raise InputError(f"tick {tick} is before the first logged tick {snaps[0]['tick']}")
    return chosen


def _dot_label(node: Mapping[str, Any]) -> str:
    kind = node["data"].get("Type", "Behaviour")
    label = node["name"]
    if kind != "Behaviour":
        label = f"{label}\n[{kind}]"
    feedback = node["data"].get("Feedback") or ""
    if feedback:
        label += "\n" + (feedback if len(feedback) <= 60 else feedback[:57] + "...")
    return label.replace('"', "'")


_SHAPES = {
    "Selector": "octagon",
    "Sequence": "box",
    "Parallel": "parallelogram",
    "Decorator": "ellipse",
}


def dot_graph(snap: Mapping[str, Any]) -> pydot.Dot:
    """Builds a status-coloured graphviz graph from a snapshot.

    Args:
        snap: A snapshot from :func:`snapshot` or a log line.

    Returns:
        The pydot graph.
    """
    graph = pydot.Dot(graph_type="digraph", rankdir="TB", ordering="out")
    graph.set_node_defaults(fontname="Helvetica", fontsize="10", style="filled")
    behaviours = snap["behaviours"]
    for node_id, node in behaviours.items():
        kind = node["data"].get("Type", "Behaviour").split(" ")[0]
        graph.add_node(
            pydot.Node(
                f'"{node_id}"',
                label=f'"{_dot_label(node)}"',
                shape=_SHAPES.get(kind, "ellipse"),
                fillcolor=node.get("colour", STATUS_COLOURS[node["status"]]),
                tooltip=f'"{node["status"]}"',
            )
        )
    for node_id, node in behaviours.items():
        for child in node["children"]:
            graph.add_edge(pydot.Edge(f'"{node_id}"', f'"{child}"'))
    return graph


def text_tree(snap: Mapping[str, Any]) -> str:
    """Unicode rendering of a snapshot without colour codes.

    Args:
        snap: A snapshot.

    Returns:
        One line per behaviour, indented by depth, with status and feedback.
    """
    behaviours = snap["behaviours"]
    lines: list[str] = []

    def visit(node_id: str, depth: int) -> None:
        node = behaviours[node_id]
        kind = node["data"].get("Type", "Behaviour")
        marker = {"Sequence": "[-]", "Selector": "[o]", "Parallel": "/_/", "Decorator": "-^-"}.get(
            kind.split(" ")[0], "-->"
        )
        if "memory" in kind:
            marker = marker.replace("[", "{").replace("]", "}")
        feedback = node["data"].get("Feedback") or ""
        line = f"{'    ' * depth}{marker} {node['name']} [{STATUS_SYMBOLS[node['status']]}]"
        if feedback:
            line += f" -- {feedback}"
        lines.append(line)
        for child in node["children"]:
            visit(child, depth + 1)

    visit(snap["root"], 0)
    return "\n".join(lines) + "\n"


def render_snapshot(snap: Mapping[str, Any], out_dir: Path, stem: str = "tree") -> dict[str, Path]:
    """Writes ``stem.dot``, ``stem.svg``, ``stem.png`` and ``stem.txt``.

    Args:
        snap: A snapshot.
        out_dir: Folder to write into (created).
        stem: File name without extension.

    Returns:
        Format to written path.

    Raises:
        InputError: If the graphviz ``dot`` binary is missing (install ``graphviz``).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    graph = dot_graph(snap)
    paths = {"dot": out_dir / f"{stem}.dot", "txt": out_dir / f"{stem}.txt"}
    paths["dot"].write_text(graph.to_string(), encoding="utf-8")
    paths["txt"].write_text(text_tree(snap), encoding="utf-8")
    dot = shutil.which("dot")
    if dot is None:
        raise InputError("graphviz 'dot' not found: install the Debian package graphviz")
    for fmt in ("svg", "png"):
        target = out_dir / f"{stem}.{fmt}"
        subprocess.run([dot, f"-T{fmt}", str(paths["dot"]), "-o", str(target)], check=True)
        paths[fmt] = target
    return paths


def render_log(log: Path, tick: int | None, out_dir: Path) -> dict[str, Path]:
    """Redraws one tick of a JSONL log.

    Args:
        log: The ``ticks.jsonl`` file.
        tick: Tick to draw; None for the last line.
        out_dir: Folder for the files.

    Returns:
        Format to written path (stem ``tick_K``).
    """
    snap = select_tick(read_log(log), tick)
    return render_snapshot(snap, out_dir, stem=f"tick_{snap['tick']}")
