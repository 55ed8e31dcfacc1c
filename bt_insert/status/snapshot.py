"""Tree snapshots in the py_trees_js message shape.

A snapshot is what py_trees_js renders::

    {"timestamp": ..., "behaviours": {id: {id, status, name, colour, children, details, data}},
     "visited_path": [ids ticked this tick],
     "blackboard": {"behaviours": {id: {key: access}}, "data": {key: text}},
     "activity": [xhtml snippets]}

plus ``tick``, ``time_s`` (clock time: virtual in simulation), ``root``, ``changed`` (a status
or the visited path differs from the previous snapshot; the timeline marks such ticks) and
``blackboard_changed`` (keys whose value text changed since the previous snapshot).

Conventions follow py_trees_js' reference producer: ``colour`` is the behaviour *type*
(sequence orange, selector cyan, parallel yellow, decorator light grey, leaf dark grey);
the status is drawn on the node by the viewer (py_trees_js highlights the node border in
the status colour). ``details`` is the line shown under the name on the canvas: a
composite's policy, a leaf's feedback message.
"""

from __future__ import annotations

import dataclasses
import html
import time
import weakref
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import py_trees

STATUS_COLOURS = {
    "SUCCESS": "#5cb85c",
    "FAILURE": "#d9534f",
    "RUNNING": "#5bc0de",
    "INVALID": "#e7e7e7",
}
"""Fill colour per status in the dot/svg/png renders."""

TYPE_COLOURS = {
    "Sequence": "#FFA500",
    "Selector": "#00FFFF",
    "Parallel": "#FFFF00",
    "Decorator": "#DDDDDD",
    "Behaviour": "#555555",
}
"""py_trees_js' colour per behaviour type (its reference producer's table)."""

STATUS_SYMBOLS = {"SUCCESS": "\u2713", "FAILURE": "\u2715", "RUNNING": "*", "INVALID": "-"}

LOGGED_ACTIVITY = frozenset(
    {
        py_trees.blackboard.ActivityType.INITIALISED.value,
        py_trees.blackboard.ActivityType.WRITE.value,
        py_trees.blackboard.ActivityType.UNSET.value,
        py_trees.blackboard.ActivityType.ACCESS_DENIED.value,
        py_trees.blackboard.ActivityType.NO_KEY.value,
        py_trees.blackboard.ActivityType.NO_OVERWRITE.value,
    }
)
"""Blackboard activity kept in a snapshot: changes and errors. Reads happen on every tick
and would make every tick a logged one, so they are left out."""

_READ = py_trees.common.Access.READ.value
_WRITE = py_trees.common.Access.WRITE.value
_EXCLUSIVE = py_trees.common.Access.EXCLUSIVE_WRITE.value
_SUMMARY_LIMIT = 240
_ACTIVITY_COLOURS = {"WRITE": "lime", "INITIALISED": "lime", "UNSET": "yellow"}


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


def behaviour_type(behaviour: py_trees.behaviour.Behaviour) -> str:
    """The py_trees_js type of a behaviour: Sequence, Selector, Parallel, Decorator or Behaviour.

    Args:
        behaviour: Any behaviour.

    Returns:
        One of the keys of :data:`TYPE_COLOURS`.
    """
    if isinstance(behaviour, py_trees.composites.Selector):
        return "Selector"
    if isinstance(behaviour, py_trees.composites.Sequence):
        return "Sequence"
    if isinstance(behaviour, py_trees.composites.Parallel):
        return "Parallel"
    if isinstance(behaviour, py_trees.decorators.Decorator):
        return "Decorator"
    return "Behaviour"


def _kind(behaviour: py_trees.behaviour.Behaviour) -> str:
    kind = behaviour_type(behaviour)
    memory = getattr(behaviour, "memory", None)
    if kind in ("Sequence", "Selector") and memory:
        return f"{kind} (memory)"
    return kind


def _policy(parallel: py_trees.composites.Parallel) -> str:
    policy = parallel.policy
    text = type(policy).__name__
    children = getattr(policy, "children", None)
    if children:
        text += " (" + ", ".join(child.name for child in children) + ")"
    if getattr(policy, "synchronise", False):
        text += ", synchronised"
    return text


def details(behaviour: py_trees.behaviour.Behaviour) -> str:
    """The line py_trees_js shows under a behaviour's name.

    Args:
        behaviour: Any behaviour.

    Returns:
        A parallel's success policy, ``with memory`` for composites that keep it, and a
        leaf's (or decorator's) feedback message.
    """
    if isinstance(behaviour, py_trees.composites.Parallel):
        return _policy(behaviour)
    if isinstance(behaviour, py_trees.composites.Composite):
        memory = "with memory" if getattr(behaviour, "memory", False) else "without memory"
        feedback = behaviour.feedback_message
        return f"{memory}: {feedback}" if feedback else memory
    return behaviour.feedback_message


@dataclasses.dataclass(frozen=True)
class _Static:
    """What never changes for one behaviour object: its id text, type and class."""

    id: str
    kind: str
    data_type: str
    colour: str
    class_name: str


_STATIC: weakref.WeakKeyDictionary[py_trees.behaviour.Behaviour, _Static] = (
    weakref.WeakKeyDictionary()
)


def _static(behaviour: py_trees.behaviour.Behaviour) -> _Static:
    info = _STATIC.get(behaviour)
    if info is None:
        kind = behaviour_type(behaviour)
        cls = type(behaviour)
        info = _Static(
            str(behaviour.id),
            kind,
            _kind(behaviour),
            TYPE_COLOURS[kind],
            f"{cls.__module__}.{cls.__qualname__}",
        )
        _STATIC[behaviour] = info
    return info


def behaviour_entry(behaviour: py_trees.behaviour.Behaviour) -> dict[str, Any]:
    """One behaviour of a snapshot.

    Args:
        behaviour: The behaviour.

    Returns:
        ``{id, status, name, colour, children, details, data}``; ``data`` holds the type,
        the Python class and the feedback message (the viewer's tooltip).
    """
    info = _static(behaviour)
    return {
        "id": info.id,
        "status": behaviour.status.value,
        "name": behaviour.name,
        "colour": info.colour,
        "children": [_static(child).id for child in behaviour.children],
        "details": details(behaviour),
        "data": {
            "Type": info.data_type,
            "Class": info.class_name,
            "Feedback": behaviour.feedback_message,
        },
    }


_Kept = tuple[bool, tuple[Any, ...], dict[str, Any]]
"""Whether a behaviour is a composite, what its entry shows, and the entry."""


class BehaviourEntries:
    """Each behaviour's snapshot entry, built again only when something it shows changed.

    A tree ticked at the control rate changes a few behaviours per tick; the others keep
    their entry, the same dictionary as in the previous snapshot, so the tick log finds
    them unchanged by identity instead of comparing every field. Entries are never edited
    after they are built (every consumer of a snapshot only reads it).
    """

    def __init__(self) -> None:
        self._kept: dict[py_trees.behaviour.Behaviour, _Kept] = {}

    def entries(self, nodes: Iterable[py_trees.behaviour.Behaviour]) -> dict[str, dict[str, Any]]:
        """The ``behaviours`` field of a snapshot of ``nodes``.

        Args:
            nodes: The tree's behaviours (``root.iterate()``).

        Returns:
            Behaviour id to :func:`behaviour_entry`, equal to one built afresh.
        """
        kept = self._kept
        seen: dict[py_trees.behaviour.Behaviour, _Kept] = {}
        entries: dict[str, dict[str, Any]] = {}
        for node in nodes:
            known = kept.get(node)
            composite = (
                isinstance(node, py_trees.composites.Composite) if known is None else known[0]
            )
            # What an entry shows beyond its _Static fields (children by identity: their
            # ids are static too). A leaf's or a decorator's details are its feedback.
            shown = (
                node.status,
                node.name,
                node.feedback_message,
                tuple(node.children),
                details(node) if composite else None,
            )
            if known is None or known[1] != shown:
                known = (composite, shown, behaviour_entry(node))
            seen[node] = known
            entry = known[2]
            entries[entry["id"]] = entry
        # Only the behaviours of this snapshot are kept: a pruned branch is let go.
        self._kept = seen
        return entries


def blackboard_access(
    behaviours: Iterable[py_trees.behaviour.Behaviour],
) -> dict[str, dict[str, str]]:
    """Which behaviour has which access to which blackboard key.

    Args:
        behaviours: The tree's behaviours (``root.iterate()``).

    Returns:
        Behaviour id to ``{absolute key: READ | WRITE | EXCLUSIVE_WRITE}``, for behaviours
        with at least one key; a key both read and written counts as written.
    """
    access: dict[str, dict[str, str]] = {}
    for node in behaviours:
        if not node.blackboards:
            continue
        keys: dict[str, str] = {}
        for client in node.blackboards:
            for key in client.read:
                keys.setdefault(key, _READ)
            for key in client.write:
                keys[key] = _WRITE
            for key in client.exclusive:
                keys[key] = _EXCLUSIVE
        if keys:
            access[_static(node).id] = dict(sorted(keys.items()))
    return access


def activity_snippet(item: py_trees.blackboard.ActivityItem) -> str:
    """One blackboard activity as the xhtml line py_trees_js' activity view shows.

    Args:
        item: An item of py_trees' blackboard activity stream.

    Returns:
        ``key: TYPE by client -> value``, escaped, with the colours of py_trees' console
        rendering of the stream.
    """
    colour = _ACTIVITY_COLOURS.get(item.activity_type, "red")
    text = (
        f'<span style="color:cyan;">{html.escape(item.key)}</span>: '
        f'<span style="color:{colour};">{html.escape(item.activity_type)}</span> '
        f"by {html.escape(item.client_name)}"
    )
    if item.activity_type in ("WRITE", "INITIALISED", "NO_OVERWRITE"):
        text += f" &#x2192; {html.escape(summarise(item.current_value))}"
    return text


def snapshot(
    root: py_trees.behaviour.Behaviour,
    *,
    tick: int,
    time_s: float,
    visited: Iterable[str] = (),
    blackboard: Mapping[str, str] | None = None,
    changed_keys: Iterable[str] = (),
    access: Mapping[str, Mapping[str, str]] | None = None,
    activity: Iterable[str] = (),
    changed: bool = True,
    behaviours: Sequence[py_trees.behaviour.Behaviour] | None = None,
    entries: BehaviourEntries | None = None,
) -> dict[str, Any]:
    """Captures the tree's state as a py_trees_js snapshot.

    Args:
        root: Root of the tree.
        tick: Tick count.
        time_s: Clock time in seconds (kept to the microsecond, as is ``timestamp``).
        visited: Ids of the behaviours ticked in this tick.
        blackboard: Key to summary text (see :func:`summarise`) of the entries to include.
        changed_keys: Keys whose values changed since the previous snapshot.
        access: Behaviour id to key access (see :func:`blackboard_access`); computed from
            the tree when None.
        activity: Blackboard activity of this tick as xhtml snippets.
        changed: Whether a status or the visited path changed since the previous snapshot.
        behaviours: ``list(root.iterate())`` if the caller has it already.
        entries: Keeps the entries of unchanged behaviours from the caller's previous
            snapshot (the tick log's); None builds every entry.

    Returns:
        The snapshot dictionary (JSON-serialisable).
    """
    nodes = list(root.iterate()) if behaviours is None else behaviours
    by_id = (
        {_static(node).id: behaviour_entry(node) for node in nodes}
        if entries is None
        else entries.entries(nodes)
    )
    return {
        "timestamp": round(time.time(), 6),
        "tick": tick,
        "time_s": round(time_s, 6),
        "root": str(root.id),
        "changed": changed,
        "behaviours": by_id,
        "visited_path": list(visited),
        "blackboard": {
            "behaviours": {
                k: dict(v)
                for k, v in (blackboard_access(nodes) if access is None else access).items()
            },
            "data": dict(blackboard or {}),
        },
        "blackboard_changed": sorted(changed_keys),
        "activity": list(activity),
    }
