"""Shared pytest set-up: colourless py_trees output and a clean blackboard per test."""

from __future__ import annotations

import os

# Threaded BLAS on tall (N, 3) products costs 20x more than it saves on two cores.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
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
