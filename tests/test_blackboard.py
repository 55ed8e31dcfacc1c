"""Blackboard schema: declared keys only, declared writers only."""

from __future__ import annotations

import py_trees
import pytest

from bt_insert import blackboard


class RankHoles(py_trees.behaviours.Dummy):
    """Named like the real writer of hole_ranking."""


def test_declared_writer_may_write_and_value_is_readable() -> None:
    behaviour = RankHoles("Rank Holes")
    client = blackboard.attach(behaviour, write=("hole_ranking",))
    client.hole_ranking = [2, 0, 1]
    assert blackboard.read_value("hole_ranking") == [2, 0, 1]


def test_undeclared_key_and_foreign_writer_are_refused() -> None:
    behaviour = py_trees.behaviours.Dummy("Other")
    with pytest.raises(blackboard.UndeclaredKeyError, match="undeclared"):
        blackboard.attach(behaviour, read=("not_a_key",))
    with pytest.raises(blackboard.UndeclaredKeyError, match="may not write /insert/hole_ranking"):
        blackboard.attach(behaviour, write=("hole_ranking",))
    with pytest.raises(blackboard.UndeclaredKeyError):
        blackboard.read_value("nope")


def test_every_key_is_namespaced() -> None:
    for spec in blackboard.KEYS.values():
        assert spec.path.startswith(blackboard.NAMESPACE + "/")
        assert spec.writers
