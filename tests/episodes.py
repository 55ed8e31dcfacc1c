"""Whole-tree episodes on the three-hole plate that several test files read.

Each runs once per pytest process (a session fixture), with every observer its readers
need attached; the tests only read what the run wrote and what was observed, so one run
serves them all instead of one identical run each. A test that requests one of
:data:`EPISODE_FIXTURES` is marked ``episode`` (see ``conftest.py``).
"""

from __future__ import annotations

import copy
import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from three_holes import SHORT_SPIRAL, three_holes_config

from bt_insert import blackboard
from bt_insert.cli import progress
from bt_insert.cli.progress import ProgressLine
from bt_insert.config import Config
from bt_insert.factory import build_cell
from bt_insert.recording import McapRecorder
from bt_insert.runner import (
    EpisodeResult,
    RunningEpisode,
    RunObserver,
    build_context,
    run_tree,
)
from bt_insert.scoring.answer import Answer, Scorer
from bt_insert.testing import DemotingScorer
from bt_insert.trees.insertion import create_root
from bt_insert.views import ViewPair

EPISODE_FIXTURES = ("first_time_run", "wrong_yaw_run")
"""The fixtures of this module; each runs a whole tree."""


class Terminal(io.StringIO):
    """A terminal the progress line draws on, kept in memory."""

    def isatty(self) -> bool:
        return True


class SnapshotKeeper:
    """Keeps the full snapshot of every line the tick log writes (a run observer)."""

    def __init__(self) -> None:
        self.snapshots: list[dict[str, Any]] = []

    def started(self, episode: RunningEpisode) -> None:
        episode.log.subscribe(lambda _line, snap: self.snapshots.append(copy.deepcopy(snap)))

    def ticked(self, episode: RunningEpisode) -> None:
        pass

    def finished(self, episode: RunningEpisode, result: object) -> None:
        pass


class ScorerSpy:
    """Passes every query to a scorer and keeps the images it was asked about.

    Args:
        inner: The scorer that answers.
    """

    def __init__(self, inner: Scorer) -> None:
        self.inner, self.name = inner, inner.name
        self.calls: list[list[np.ndarray]] = []

    def _keep(self, peg: ViewPair, pairs: Sequence[ViewPair]) -> None:
        images = [peg.cross.image, peg.angled.image]
        for pair in pairs:
            images += [pair.cross.image, pair.angled.image]
        self.calls.append([image.copy() for image in images])

    def score_holes(self, peg: ViewPair, holes: Sequence[ViewPair]) -> list[Answer]:
        self._keep(peg, holes)
        return list(self.inner.score_holes(peg, holes))

    def score_rotations(self, peg: ViewPair, rotations: Sequence[ViewPair]) -> list[Answer]:
        self._keep(peg, rotations)
        return list(self.inner.score_rotations(peg, rotations))


@dataclass(frozen=True)
class FirstTimeRun:
    """The plain episode: the mating hole ranked first and inserted at the first attempt.

    Attributes:
        config: Its configuration (``three_holes_config()``).
        out: The run's output folder.
        result: The episode result.
        mcap: The recording of the run.
        recorder: The recorder that wrote it.
        cycles: Control cycles the loop ran.
        samples: F/T samples the driver decoded.
        T_tool_camera: The hand-eye transform the executive used.
        overview_camera_pose: Where the executive believed the camera was at the overview.
        overview_time_s: When the overview was taken (cell clock).
        hole_centres_mm: Detected hole centroids by candidate index (world, mm).
        snapshots: Every full snapshot the tick log wrote, in order.
        progress: What the progress line drew on its terminal (refreshed every tick).
    """

    config: Config
    out: Path
    result: EpisodeResult
    mcap: Path
    recorder: McapRecorder
    cycles: int
    samples: int
    T_tool_camera: np.ndarray
    overview_camera_pose: np.ndarray
    overview_time_s: float
    hole_centres_mm: dict[int, np.ndarray]
    snapshots: list[dict[str, Any]]
    progress: str


@pytest.fixture(scope="session")
def first_time_run(tmp_path_factory: pytest.TempPathFactory) -> FirstTimeRun:
    """The plain episode, recorded, its snapshots kept and its progress line drawn."""
    folder = tmp_path_factory.mktemp("first_time")
    config = three_holes_config()
    context = build_context(config, build_cell)
    recorder = McapRecorder(folder / "run.mcap")
    keeper = SnapshotKeeper()
    terminal = Terminal()
    with pytest.MonkeyPatch.context() as patch:
        # Every tick redrawn, cut to a width that holds every part of the line (a pytest
        # worker's terminal width differs from a shell's).
        patch.setattr(progress, "REFRESH_S", 0.0)
        patch.setenv("COLUMNS", "400")
        observers: list[RunObserver] = [recorder, keeper, ProgressLine(terminal)]
        result = run_tree(create_root(config), context, folder / "out", observers=observers)
    overview: Any = blackboard.read_value("overview")
    candidates: Any = blackboard.read_value("candidates")
    return FirstTimeRun(
        config=config,
        out=folder / "out",
        result=result,
        mcap=folder / "run.mcap",
        recorder=recorder,
        cycles=context.loop.cycles,
        samples=context.cell.ft_sensor.counters.samples,  # type: ignore[attr-defined]
        T_tool_camera=np.asarray(context.cell.T_tool_camera, dtype=float),
        overview_camera_pose=np.asarray(overview.T_world_camera, dtype=float),
        overview_time_s=float(overview.timestamp),
        hole_centres_mm={c.index: np.asarray(c.centroid_world, float) for c in candidates},
        snapshots=keeper.snapshots,
        progress=terminal.getvalue(),
    )


@dataclass(frozen=True)
class WrongYawRun:
    """An episode whose first yaw is wrong (the scorer's best two rotations swapped): the
    first attempt fails, the second inserts.

    Attributes:
        config: Its configuration (the three-hole plate, a short spiral).
        out: The run's output folder.
        result: The episode result.
        scorer_inputs: Per scorer query, every image it was asked about (peg, then holes
            or rotations, cross before angled).
    """

    config: Config
    out: Path
    result: EpisodeResult
    scorer_inputs: list[list[np.ndarray]]


@pytest.fixture(scope="session")
def wrong_yaw_run(tmp_path_factory: pytest.TempPathFactory) -> WrongYawRun:
    """The wrong-first-yaw episode, with every scorer input kept."""
    out = tmp_path_factory.mktemp("wrong_yaw")
    config = three_holes_config(**SHORT_SPIRAL)
    context = build_context(config, build_cell)
    spy = ScorerSpy(DemotingScorer(context.scorer, rotations=True))
    context.scorer = spy
    result = run_tree(create_root(config), context, out)
    return WrongYawRun(config=config, out=out, result=result, scorer_inputs=spy.calls)
