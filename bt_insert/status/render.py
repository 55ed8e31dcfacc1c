"""Status-coloured renders of a snapshot: graphviz dot/svg/png and unicode text.

Renders are drawn from a snapshot (:mod:`bt_insert.status.snapshot`), so the final tree and
any tick of a log replay through the same code (``bt-insert render LOG --tick K``). Each
node is filled with its status colour and outlined in its py_trees_js type colour; the
tree is laid out left to right so that the many leaves stack vertically and the picture
stays readable at page width. With ``visited_only`` only the visited branches are drawn
(:mod:`bt_insert.status.collapse`): each other subtree is its root alone, in its status,
with a double outline and the number of behaviours it hides.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pydot

from bt_insert.errors import InputError
from bt_insert.output_dir import prepare_dir, write_bytes, write_text
from bt_insert.status.collapse import collapse_tree
from bt_insert.status.snapshot import STATUS_COLOURS, STATUS_SYMBOLS, TYPE_COLOURS
from bt_insert.status.ticklog import read_log, select_tick

DOT_TIMEOUT_S = 60.0
"""Longest a graphviz ``dot`` render may take before it is killed."""


def _node_data(node: Mapping[str, Any]) -> Mapping[str, str]:
    """A behaviour's ``data`` (type, feedback, ...): optional in a snapshot."""
    data: Mapping[str, str] = node.get("data", {})
    return data


def _dot_label(node: Mapping[str, Any], hidden: int | None = None) -> str:
    kind = _node_data(node).get("Type", "Behaviour")
    label = node["name"]
    if kind != "Behaviour":
        label = f"{label}\n[{kind}]"
    feedback = _node_data(node).get("Feedback") or ""
    if feedback:
        label += "\n" + (feedback if len(feedback) <= 60 else feedback[:57] + "...")
    if hidden is not None:
        label += f"\n+{hidden} collapsed, {node['status']}"
    return label


def _quoted(text: str) -> str:
    """A DOT quoted string: backslashes and quotes escaped, so no text ends the string."""
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'


_SHAPES = {
    "Selector": "octagon",
    "Sequence": "box",
    "Parallel": "parallelogram",
    "Decorator": "ellipse",
    "Behaviour": "box",
}


def dot_graph(snap: Mapping[str, Any], *, visited_only: bool = False) -> pydot.Dot:
    """Builds a status-coloured graphviz graph from a snapshot.

    Args:
        snap: A snapshot from :func:`bt_insert.status.snapshot.snapshot` or a log.
        visited_only: Draw only the visited branches; every other subtree is one node
            (its root, double outlined, labelled with the number of behaviours it hides).

    Returns:
        The pydot graph: fill by status, outline by behaviour type, laid out left to right.
    """
    graph = pydot.Dot(
        graph_type="digraph", rankdir="LR", ordering="out", nodesep="0.08", ranksep="0.35"
    )
    graph.set_node_defaults(
        fontname="Helvetica", fontsize="11", style="filled", penwidth="2.5", margin="0.08,0.03"
    )
    graph.set_edge_defaults(arrowsize="0.6")
    behaviours = snap["behaviours"]
    shown: Sequence[str] = list(behaviours)
    collapsed: Mapping[str, int] = {}
    if visited_only:
        view = collapse_tree(snap)
        shown, collapsed = view.shown, view.collapsed
    for node_id in shown:
        node = behaviours[node_id]
        kind = _node_data(node).get("Type", "Behaviour").split(" ")[0]
        graph.add_node(
            pydot.Node(
                _quoted(node_id),
                label=_quoted(_dot_label(node, collapsed.get(node_id))),
                shape=_SHAPES.get(kind, "box"),
                fillcolor=STATUS_COLOURS[node["status"]],
                color=TYPE_COLOURS.get(kind, TYPE_COLOURS["Behaviour"]),
                tooltip=_quoted(node["status"]),
                peripheries="2" if node_id in collapsed else "1",
            )
        )
    for node_id in shown:
        if node_id not in collapsed:
            for child in behaviours[node_id]["children"]:
                graph.add_edge(pydot.Edge(_quoted(node_id), _quoted(child)))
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
        kind = _node_data(node).get("Type", "Behaviour")
        marker = {"Sequence": "[-]", "Selector": "[o]", "Parallel": "/_/", "Decorator": "-^-"}.get(
            kind.split(" ")[0], "-->"
        )
        if "memory" in kind:
            marker = marker.replace("[", "{").replace("]", "}")
        feedback = _node_data(node).get("Feedback") or ""
        line = f"{'    ' * depth}{marker} {node['name']} [{STATUS_SYMBOLS[node['status']]}]"
        if feedback:
            line += f" -- {feedback}"
        lines.append(line)
        for child in node["children"]:
            visit(child, depth + 1)

    visit(snap["root"], 0)
    return "\n".join(lines) + "\n"


def render_snapshot(
    snap: Mapping[str, Any], out_dir: Path, stem: str = "tree", *, visited_only: bool = False
) -> dict[str, Path]:
    """Writes ``stem.dot``, ``stem.svg``, ``stem.png`` and ``stem.txt``.

    Args:
        snap: A snapshot.
        out_dir: Folder to write into (created).
        stem: File name without extension.
        visited_only: Draw only the visited branches in the dot, svg and png (see
            :func:`dot_graph`); the text tree stays whole.

    Returns:
        Format to written path.

    Raises:
        InputError: If the folder cannot be written, or the graphviz ``dot`` binary is
            missing (install ``graphviz``), fails or takes longer than
            :data:`DOT_TIMEOUT_S`; the .dot and .txt files are written before.
    """
    out_dir = prepare_dir(out_dir)
    source = dot_graph(snap, visited_only=visited_only).to_string()
    paths = {
        "dot": write_text(out_dir / f"{stem}.dot", source),
        "txt": write_text(out_dir / f"{stem}.txt", text_tree(snap)),
    }
    dot = shutil.which("dot")
    if dot is None:
        raise InputError("graphviz 'dot' not found: install the Debian package graphviz")
    for fmt in ("svg", "png"):
        # dot writes to a pipe, never to a path in the folder, so the file is written
        # atomically like every other and a link planted under its name is not followed.
        try:
            done = subprocess.run(
                [dot, f"-T{fmt}"],
                input=source.encode("utf-8"),
                capture_output=True,
                timeout=DOT_TIMEOUT_S,
                check=False,
            )
        except subprocess.TimeoutExpired:
            raise InputError(
                f"graphviz 'dot' took longer than {DOT_TIMEOUT_S:.0f} s on {paths['dot']}; killed"
            ) from None
        if done.returncode != 0:
            detail = done.stderr.decode("utf-8", "replace").strip()[:300]
            raise InputError(f"graphviz 'dot -T{fmt}' failed on {paths['dot']}: {detail}")
        paths[fmt] = write_bytes(out_dir / f"{stem}.{fmt}", done.stdout)
    return paths


def render_log(
    log: Path, tick: int | None, out_dir: Path, *, visited_only: bool = False
) -> dict[str, Path]:
    """Redraws one tick of a JSONL log.

    Args:
        log: The ``ticks.jsonl`` file.
        tick: Tick to draw; None for the last line.
        out_dir: Folder for the files.
        visited_only: Draw only the visited branches (see :func:`dot_graph`).

    Returns:
        Format to written path (stem ``tick_K``).
    """
    snap = select_tick(read_log(log), tick)
    return render_snapshot(snap, out_dir, stem=f"tick_{snap['tick']}", visited_only=visited_only)
