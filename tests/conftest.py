"""Shared pytest set-up: colourless py_trees output and a clean blackboard per test."""

from __future__ import annotations

import os

os.environ.setdefault("PY_TREES_DISABLE_COLORS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("YOLO_OFFLINE", "1")

from collections.abc import Iterator

import py_trees
import pytest


@pytest.fixture(autouse=True)
def _clean_blackboard() -> Iterator[None]:
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()
