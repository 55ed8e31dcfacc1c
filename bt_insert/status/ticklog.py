"""The JSONL tick log: keyframes plus deltas, written per tick, rebuilt exactly on reading.

One line per tick in which anything changed (a status, a feedback message, the visited
path, a blackboard value, blackboard activity). A line is either

* a **keyframe**: the whole snapshot (:func:`bt_insert.status.snapshot.snapshot`), exactly
  what py_trees_js renders. The first line, the last line and the first line at least
  ``keyframe_every`` ticks after the previous keyframe are keyframes; or
* a **delta** (``"delta": 1``): the per-tick fields (``timestamp``, ``tick``, ``time_s``,
  ``changed``, ``blackboard_changed``, ``activity``) and only what differs from the line
  before: the changed fields of changed behaviours (``behaviours``), whole entries of
  behaviours whose fields differ in kind (``replaced``), ``removed`` behaviour ids, the
  ``visited_path`` if it differs, changed or new blackboard texts (``blackboard_data``),
  ``blackboard_unset`` keys, the key access map if it differs (``blackboard_behaviours``)
  and ``root`` if it differs.

:func:`iter_log` applies the deltas in order, so every line rebuilds to the full snapshot
the writer saw. A log written before deltas existed (every line a keyframe) reads the same.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, TextIO

import py_trees

from bt_insert.errors import InputError
from bt_insert.inputs import MAX_LOG_BYTES, read_text
from bt_insert.output_dir import open_new_text
from bt_insert.snapshot_schema import check_snapshot
from bt_insert.status.snapshot import (
    LOGGED_ACTIVITY,
    BehaviourEntries,
    activity_snippet,
    blackboard_access,
    snapshot,
    summarise,
)

DEFAULT_KEYFRAME_EVERY = 200
"""Ticks between keyframes: bounds the deltas a reader applies to reach any tick."""

PER_TICK_FIELDS = ("timestamp", "tick", "time_s", "changed", "blackboard_changed", "activity")
"""Fields that describe the tick, not the state carried forward: never inherited."""

_PER_TICK_DEFAULTS: dict[str, Any] = {"changed": False, "blackboard_changed": [], "activity": []}
"""Per-tick fields a delta leaves out when they hold these values."""

_UNTOUCHED = frozenset(
    {
        py_trees.blackboard.ActivityType.READ.value,
        py_trees.blackboard.ActivityType.NO_KEY.value,
        py_trees.blackboard.ActivityType.ACCESS_DENIED.value,
    }
)
"""Blackboard activity that leaves a value as it was."""

_ClientKeys = tuple[
    py_trees.behaviour.Behaviour, py_trees.blackboard.Client, set[str], set[str], set[str]
]
"""A behaviour, one of its blackboard clients and the keys it reads, writes, owns."""

LineListener = Callable[[str, dict[str, Any]], None]
"""Called with each written line (JSON text, no newline) and the full snapshot it encodes."""


def encode_delta(previous: dict[str, Any], current: dict[str, Any]) -> dict[str, Any]:
    """The delta line that turns ``previous`` into ``current``.

    Args:
        previous: Full snapshot of the previous line.
        current: Full snapshot of this line.

    Returns:
        The delta (see the module docstring); :func:`apply_delta` inverts it.
    """
    delta: dict[str, Any] = {"delta": 1}
    for name in PER_TICK_FIELDS:
        if name not in _PER_TICK_DEFAULTS or current[name] != _PER_TICK_DEFAULTS[name]:
            delta[name] = current[name]
    if current["root"] != previous["root"]:
        delta["root"] = current["root"]
    old_behaviours = previous["behaviours"]
    fields: dict[str, dict[str, Any]] = {}
    replaced: dict[str, dict[str, Any]] = {}
    for node_id, entry in current["behaviours"].items():
        old = old_behaviours.get(node_id)
        if old is entry:
            continue  # kept from the previous snapshot (see BehaviourEntries)
        if old is None or old.keys() != entry.keys():
            replaced[node_id] = entry
            continue
        changed = {name: value for name, value in entry.items() if old[name] != value}
        if "data" in changed and old["data"].keys() == entry["data"].keys():
            # Only the changed items of ``data`` (usually just the feedback message).
            changed["data"] = {k: v for k, v in entry["data"].items() if old["data"][k] != v}
        if changed:
            fields[node_id] = changed
    if fields:
        delta["behaviours"] = fields
    if replaced:
        delta["replaced"] = replaced
    removed = [node_id for node_id in old_behaviours if node_id not in current["behaviours"]]
    if removed:
        delta["removed"] = removed
    if current["visited_path"] != previous["visited_path"]:
        delta["visited_path"] = current["visited_path"]
    old_board, board = previous["blackboard"], current["blackboard"]
    data = {k: v for k, v in board["data"].items() if old_board["data"].get(k, None) != v}
    if data:
        delta["blackboard_data"] = data
    unset = [k for k in old_board["data"] if k not in board["data"]]
    if unset:
        delta["blackboard_unset"] = unset
    if board["behaviours"] != old_board["behaviours"]:
        delta["blackboard_behaviours"] = board["behaviours"]
    return delta


def apply_delta(previous: dict[str, Any], delta: dict[str, Any]) -> dict[str, Any]:
    """Rebuilds the full snapshot of a delta line.

    Args:
        previous: Full snapshot of the line before (left unchanged).
        delta: The delta line.

    Returns:
        The full snapshot.
    """
    behaviours = {node_id: dict(entry) for node_id, entry in previous["behaviours"].items()}
    for node_id in delta.get("removed", ()):
        behaviours.pop(node_id, None)
    for node_id, changed in delta.get("behaviours", {}).items():
        entry = behaviours[node_id]
        if "data" in changed:
            changed = {**changed, "data": {**entry.get("data", {}), **changed["data"]}}
        entry.update(changed)
    behaviours.update(delta.get("replaced", {}))
    data = dict(previous["blackboard"]["data"])
    for key in delta.get("blackboard_unset", ()):
        data.pop(key, None)
    data.update(delta.get("blackboard_data", {}))
    snap = {name: value for name, value in previous.items() if name not in PER_TICK_FIELDS}
    for name in PER_TICK_FIELDS:
        snap[name] = delta[name] if name in delta else copy.copy(_PER_TICK_DEFAULTS[name])
    snap["root"] = delta.get("root", previous["root"])
    snap["behaviours"] = behaviours
    snap["visited_path"] = delta.get("visited_path", previous["visited_path"])
    snap["blackboard"] = {
        "behaviours": delta.get("blackboard_behaviours", previous["blackboard"]["behaviours"]),
        "data": data,
    }
    return snap


def copy_snapshot(snap: dict[str, Any]) -> dict[str, Any]:
    """An independent copy of a snapshot (about ten times faster than ``copy.deepcopy``).

    Args:
        snap: A snapshot: JSON values whose containers nest as the snapshot shape says.

    Returns:
        A copy sharing no mutable container with ``snap``.
    """
    copied = {
        name: copy.deepcopy(value) if isinstance(value, dict | list) else value
        for name, value in snap.items()
        if name not in ("behaviours", "blackboard")
    }
    copied["behaviours"] = {
        node_id: {
            name: dict(value)
            if isinstance(value, dict)
            else list(value)
            if isinstance(value, list)
            else value
            for name, value in entry.items()
        }
        for node_id, entry in snap["behaviours"].items()
    }
    board = snap.get("blackboard")
    if isinstance(board, dict):
        copied["blackboard"] = {
            name: {k: dict(v) if isinstance(v, dict) else v for k, v in value.items()}
            if isinstance(value, dict)
            else copy.deepcopy(value)
            for name, value in board.items()
        }
    return copied


def _dumps(value: dict[str, Any]) -> str:
    return json.dumps(value, separators=(",", ":"), ensure_ascii=False)


class TickLog:
    """Writes the tick log of a tree: one line per tick in which anything changed.

    Attach it to the tree before the first tick (``log.attach(tree)``): that adds the
    visitor that records which behaviours each tick visits, the post-tick handler, and
    enables py_trees' blackboard activity stream.

    Args:
        path: Output file (created, truncated).
        clock_now: Callable returning the clock time in seconds.
        blackboard_keys: Absolute blackboard keys whose values are logged.
        keyframe_every: Ticks between keyframes (see the module docstring).
    """

    def __init__(
        self,
        path: Path,
        clock_now: Callable[[], float],
        blackboard_keys: Iterable[str],
        *,
        keyframe_every: int = DEFAULT_KEYFRAME_EVERY,
    ) -> None:
        if keyframe_every < 1:
            raise ValueError(f"keyframe_every must be at least 1, got {keyframe_every}")
        self.path = path
        self._clock_now = clock_now
        self._keys = list(blackboard_keys)
        self._keyframe_every = keyframe_every
        self._file: TextIO = open_new_text(path)
        self._listeners: list[LineListener] = []
        self._last_keyframe_tick: int | None = None
        self._summaries: dict[str, tuple[Any, str]] = {}
        self._access_kept: tuple[list[_ClientKeys], dict[str, dict[str, str]]] | None = None
        self._entries = BehaviourEntries()
        self.lines = 0
        self.keyframes = 0
        self.bytes_written = 0
        self.last: dict[str, Any] | None = None

    def attach(self, tree: py_trees.trees.BehaviourTree) -> None:
        """Hooks the log into ``tree``.

        Args:
            tree: The tree, not yet ticked.
        """
        if not any(isinstance(v, py_trees.visitors.SnapshotVisitor) for v in tree.visitors):
            tree.visitors.append(py_trees.visitors.SnapshotVisitor())
        if py_trees.blackboard.Blackboard.activity_stream is None:
            py_trees.blackboard.Blackboard.enable_activity_stream()
        tree.add_post_tick_handler(self.record)

    def subscribe(self, listener: LineListener) -> None:
        """Calls ``listener(line, snapshot)`` for every line written from now on.

        Args:
            listener: The callback (live viewer, recorder); it runs on the ticking thread.
        """
        self._listeners.append(listener)

    def record(self, tree: py_trees.trees.BehaviourTree) -> None:
        """Post-tick handler: logs the tree if anything changed in this tick.

        Args:
            tree: The ticking tree.
        """
        # py_trees counts a tick after its post-tick handlers: this is tick count + 1.
        self.write(tree, force=False, tick=tree.count + 1)

    def _board(self) -> dict[str, str]:
        """Summaries of the logged keys; only those touched this tick are summarised anew.

        A key is touched when the activity stream shows it written, unset or accessed for
        modification (py_trees' ``ACCESSED``), or when it holds another object than when
        it was last summarised (a write past the clients). The summary kept holds its
        value, so an object's identity is never reused for another one.
        """
        storage = py_trees.blackboard.Blackboard.storage
        stream = py_trees.blackboard.Blackboard.activity_stream
        touched = (
            None
            if stream is None
            else {item.key for item in stream.data if item.activity_type not in _UNTOUCHED}
        )
        board: dict[str, str] = {}
        for key in self._keys:
            if key not in storage:
                self._summaries.pop(key, None)  # an unset value is not kept alive
                continue
            value = storage[key]
            kept = self._summaries.get(key)
            if kept is None or kept[0] is not value or touched is None or key in touched:
                kept = self._summaries[key] = (value, summarise(value))
            board[key] = kept[1]
        return board

    def _access(self, nodes: list[py_trees.behaviour.Behaviour]) -> dict[str, dict[str, str]]:
        """:func:`blackboard_access` of the tree, kept while no client's keys change."""
        kept = self._access_kept
        if kept is not None and _same_clients(kept[0], nodes):
            return kept[1]
        signature = [
            (node, client, set(client.read), set(client.write), set(client.exclusive))
            for node in nodes
            for client in node.blackboards
        ]
        self._access_kept = (signature, blackboard_access(nodes))
        return self._access_kept[1]

    @staticmethod
    def _visited(tree: py_trees.trees.BehaviourTree) -> list[str]:
        for visitor in tree.visitors:
            if isinstance(visitor, py_trees.visitors.SnapshotVisitor):
                return [str(node_id) for node_id in visitor.visited]
        return []

    @staticmethod
    def _activity() -> list[str]:
        stream = py_trees.blackboard.Blackboard.activity_stream
        if stream is None:
            return []
        items = [activity_snippet(i) for i in stream.data if i.activity_type in LOGGED_ACTIVITY]
        stream.clear()
        return items

    def write(
        self, tree: py_trees.trees.BehaviourTree, force: bool, tick: int | None = None
    ) -> bool:
        """Logs the tree.

        Args:
            tree: The tree.
            force: Log even when nothing changed, as a keyframe (used for the final line).
            tick: Number of the tick (1 for the first); ``tree.count`` (ticks done) if None.

        Returns:
            True when a line was written.
        """
        root = tree.root
        nodes = list(root.iterate())
        board = self._board()
        previous = self.last
        snap = snapshot(
            root,
            tick=tree.count if tick is None else tick,
            time_s=float(self._clock_now()),
            visited=self._visited(tree),
            blackboard=board,
            access=self._access(nodes),
            activity=self._activity(),
            behaviours=nodes,
            entries=self._entries,
        )
        if previous is not None:
            old_data = previous["blackboard"]["data"]
            snap["blackboard_changed"] = sorted(k for k, v in board.items() if old_data.get(k) != v)
            old_behaviours = previous["behaviours"]
            snap["changed"] = snap["visited_path"] != previous["visited_path"] or any(
                old is not entry and (old or {}).get("status") != entry["status"]
                for node_id, entry in snap["behaviours"].items()
                for old in (old_behaviours.get(node_id),)
            )
        else:
            snap["blackboard_changed"] = sorted(board)
        if not force and previous is not None and _same_state(previous, snap):
            return False
        keyframe = (
            force
            or previous is None
            or self._last_keyframe_tick is None
            or snap["tick"] - self._last_keyframe_tick >= self._keyframe_every
        )
        if keyframe:
            line = _dumps(snap)
            self._last_keyframe_tick = snap["tick"]
            self.keyframes += 1
        else:
            assert previous is not None
            line = _dumps(encode_delta(previous, snap))
        self._file.write(line + "\n")
        self._file.flush()
        self.lines += 1
        self.bytes_written += len(line.encode("utf-8")) + 1
        self.last = snap
        for listener in self._listeners:
            listener(line, snap)
        return True

    def close(self) -> None:
        """Closes the file."""
        self._file.close()


def _same_clients(signature: list[_ClientKeys], nodes: list[py_trees.behaviour.Behaviour]) -> bool:
    """Whether the tree's blackboard clients are those of ``signature``, with the same keys.

    Compared in place, without building the tree's signature anew on every tick.
    """
    count = len(signature)
    index = 0
    for node in nodes:
        for client in node.blackboards:
            if index == count:
                return False
            known_node, known_client, read, write, exclusive = signature[index]
            if (
                known_node is not node
                or known_client is not client
                or client.read != read
                or client.write != write
                or client.exclusive != exclusive
            ):
                return False
            index += 1
    return index == count


def _same_state(previous: dict[str, Any], current: dict[str, Any]) -> bool:
    return (
        not current["activity"]
        and current["behaviours"] == previous["behaviours"]
        and current["visited_path"] == previous["visited_path"]
        and current["blackboard"] == previous["blackboard"]
        and current["root"] == previous["root"]
    )


def _not_json(constant: str) -> None:
    # Python reads NaN and Infinity, JSON (and the viewer page's JSON.parse) does not.
    raise ValueError(f"{constant} is not a JSON value")


def decode_lines(lines: Iterable[str], source: str = "<log>") -> Iterator[dict[str, Any]]:
    """Rebuilds full snapshots from log lines (keyframes and deltas).

    Args:
        lines: The lines of a tick log, in order.
        source: Name used in error messages (the file).

    Yields:
        One full snapshot per non-empty line.

    Raises:
        InputError: If a line is not JSON, not a snapshot, or a delta precedes every
            keyframe (file and line named).
    """
    previous: dict[str, Any] | None = None
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line, parse_constant=_not_json)
        except json.JSONDecodeError as error:
            raise InputError(f"{source}:{number}: not JSON: {error.msg}") from None
        except ValueError as error:
            raise InputError(f"{source}:{number}: not JSON: {error}") from None
        if not isinstance(record, dict):
            raise InputError(f"{source}:{number}: not a tree snapshot")
        if record.get("delta"):
            if previous is None:
                raise InputError(f"{source}:{number}: a delta line before the first keyframe")
            try:
                snap = apply_delta(previous, record)
            except (KeyError, TypeError, AttributeError, ValueError) as error:
                raise InputError(f"{source}:{number}: malformed delta line: {error!r}") from None
        else:
            snap = record
        # Every rebuilt line is checked: renderers and file names rely on its shape.
        previous = check_snapshot(snap, f"{source}:{number}")
        yield snap


def iter_log(path: Path) -> Iterator[dict[str, Any]]:
    """Full snapshots of a tick log, one per line.

    Args:
        path: The ``ticks.jsonl`` file.

    Yields:
        The rebuilt snapshots in order (each a fresh dictionary).

    Raises:
        InputError: If the file is missing, too large or not UTF-8, or a line is bad (file,
            line and field named).
    """
    text = read_text(path, max_bytes=MAX_LOG_BYTES)
    for snap in decode_lines(text.splitlines(), source=str(path)):
        yield copy_snapshot(snap)


def read_log(path: Path) -> list[dict[str, Any]]:
    """Reads a JSONL tick log.

    Args:
        path: The ``ticks.jsonl`` file.

    Returns:
        The full snapshots in order.

    Raises:
        InputError: If the file is missing, empty or a line is bad (file and line named).
    """
    snaps = list(iter_log(path))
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
