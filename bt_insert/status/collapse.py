"""The collapsed view of a snapshot: only the visited branches open.

A behaviour tree of an insertion holds some 55 to 80 behaviours, most of them finished or
not yet started at any tick. The collapsed view opens a composite only if it was ticked
on the drawn tick (it is on the ``visited_path``): the running branch, or at the last tick
the branch that decided the run. Every other subtree is shown as its root alone, which
carries the subtree's status. A reader's own choice (open or closed) for a behaviour
overrides the rule.

The replay page (``bt_insert/viewer/static/viewer.js``, ``collapseTree``) applies the same
rule; the viewer tests check that both show the same behaviours.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class CollapsedTree:
    """What the collapsed view of a snapshot shows.

    Attributes:
        shown: The behaviours drawn, depth first from the root, children in order.
        collapsed: Each drawn behaviour whose children are hidden, with the number of
            behaviours hidden beneath it.
    """

    shown: tuple[str, ...]
    collapsed: Mapping[str, int]


def subtree_size(behaviours: Mapping[str, Mapping[str, Any]], node_id: str) -> int:
    """The number of behaviours beneath ``node_id`` (not counting it).

    Args:
        behaviours: A snapshot's ``behaviours``.
        node_id: A behaviour in it.

    Returns:
        The count of its descendants.
    """
    return sum(1 + subtree_size(behaviours, child) for child in behaviours[node_id]["children"])


def collapse_tree(
    snap: Mapping[str, Any], choices: Mapping[str, bool] | None = None
) -> CollapsedTree:
    """The collapsed view of a snapshot.

    Args:
        snap: A snapshot (from :func:`bt_insert.status.snapshot.snapshot` or a log); one
            without ``visited_path`` shows its root alone.
        choices: Behaviour id to open (True) or closed (False), overriding the rule for
            that behaviour; ids not in the snapshot are ignored.

    Returns:
        The drawn behaviours and the collapsed ones among them.
    """
    behaviours = snap["behaviours"]
    visited = set(snap.get("visited_path", ()))
    chosen = choices or {}
    shown: list[str] = []
    collapsed: dict[str, int] = {}

    def visit(node_id: str) -> None:
        shown.append(node_id)
        children = behaviours[node_id]["children"]
        if not children:
            return
        if chosen.get(node_id, node_id in visited):
            for child in children:
                visit(child)
        else:
            collapsed[node_id] = subtree_size(behaviours, node_id)

    visit(snap["root"])
    return CollapsedTree(shown=tuple(shown), collapsed=collapsed)
