"""Shared pytest set-up: colourless py_trees output, a clean blackboard per test, the
three-hole scene for the ``bt_insert.testing`` plugin's simulated cell, and the ``episode``
marker kept honest.

The plugin itself is loaded through its ``pytest11`` entry point, as in a user's project.
"""

from __future__ import annotations

import os

# Threaded BLAS on tall (N, 3) products costs 20x more than it saves on two cores.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("PY_TREES_DISABLE_COLORS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("YOLO_OFFLINE", "1")

from collections.abc import Generator

import pluggy
import pytest
from three_holes import three_holes_config

from bt_insert.config import Config
from bt_insert.geometry import FloatArray
from bt_insert.sim.robot import SimRobot

pytest_plugins = ("pytester", "episodes")

EPISODE_CYCLES = 7000
"""Control cycles of the simulated cell above which a test is an episode test: the shortest
whole episode, the ideal three-hole plate inserted at the first attempt, takes 7,400."""


class _Cycles:
    """Control cycles every simulated arm of this process has stepped, all together."""

    count = 0


_step = SimRobot.step


def _counted_step(robot: SimRobot, now: float) -> FloatArray:
    _Cycles.count += 1
    return _step(robot, now)


# Counted on the class, so every simulated cell of the process is seen, however it is built.
SimRobot.step = _counted_step  # type: ignore[method-assign,assignment]

_CYCLES_BEFORE = pytest.StashKey[int]()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Marks ``episode`` every test that reads a shared whole-tree episode."""
    from episodes import EPISODE_FIXTURES  # once pytest has loaded it as a plugin

    for item in items:
        if set(getattr(item, "fixturenames", ())) & set(EPISODE_FIXTURES):
            item.add_marker(pytest.mark.episode)


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> Generator[None, None, None]:
    # Before any fixture of the test: an episode run by a module fixture counts as well.
    item.stash[_CYCLES_BEFORE] = _Cycles.count
    yield


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(
    item: pytest.Item, call: pytest.CallInfo[None]
) -> Generator[None, pluggy.Result[pytest.TestReport], None]:
    """Fails a passing test that ran the simulated cell for an episode without the
    ``episode`` marker, so that ``make test-fast`` stays the fast loop as tests are added.

    Only this process is seen: a test whose episodes run in other processes (the command
    line in a subprocess, evaluation workers) is marked by hand.
    """
    outcome = yield
    report = outcome.get_result()
    if call.when != "call" or not report.passed or item.get_closest_marker("episode"):
        return
    cycles = _Cycles.count - item.stash.get(_CYCLES_BEFORE, _Cycles.count)
    if cycles > EPISODE_CYCLES:
        report.outcome = "failed"
        report.longrepr = (
            f"{item.nodeid} ran {cycles} control cycles of the simulated cell, more than "
            f"{EPISODE_CYCLES}, an episode's worth: mark it @pytest.mark.episode (make "
            "test-fast leaves those out)"
        )


@pytest.fixture(autouse=True)
def _clean_blackboard(clean_blackboard: None) -> None:
    """Every test starts and ends with an empty blackboard (the plugin's fixture)."""


@pytest.fixture(scope="session")
def sim_config() -> Config:
    """The plugin's simulated cell runs the three-hole plate in this suite."""
    return three_holes_config()
