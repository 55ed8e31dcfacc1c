"""The run's one-line progress display, --quiet, and py_trees' own renderer on our trees."""

from __future__ import annotations

import argparse
import io
import subprocess
import sys
from pathlib import Path
from typing import cast

import pytest
from episodes import FirstTimeRun

from bt_insert.cli.progress import ProgressLine
from bt_insert.cli.run import run_observers
from bt_insert.runner import RunningEpisode


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_line_shows_phase_attempt_and_force(first_time_run: FirstTimeRun) -> None:
    frames = first_time_run.progress.split("\r\x1b[2K")
    assert frames[-1] == ""  # cleared at the end
    shown = [frame for frame in frames if frame]
    assert any("Detect Holes" in frame for frame in shown)
    assert any("Spiral 1 1" in frame and "attempt 1/4 (hole" in frame for frame in shown)
    assert all(frame.startswith("tick ") and "|F|=" in frame for frame in shown[1:])
    assert all("\n" not in frame for frame in shown)


def test_progress_line_is_silent_off_a_terminal_and_with_quiet() -> None:
    stream = io.StringIO()
    line = ProgressLine(stream)
    episode = cast(RunningEpisode, None)  # never looked at off a terminal
    line.started(episode)
    line.ticked(episode)
    line.finished(episode, None)
    assert stream.getvalue() == ""
    args = argparse.Namespace(quiet=True, live=None, record=None)
    assert run_observers(args) == []
    args.quiet = False
    assert [type(o).__name__ for o in run_observers(args)] == ["ProgressLine"]


@pytest.mark.parametrize("tree", ["insertion", "perception_only"])
def test_py_trees_render_draws_our_trees(tmp_path: Path, tree: str) -> None:
    program = Path(sys.executable).with_name("py-trees-render")
    done = subprocess.run(
        [str(program), f"bt_insert.trees.{tree}.create_root"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    dots = list(tmp_path.glob("*.dot"))
    assert len(dots) == 1 and list(tmp_path.glob("*.png"))
    expected = "Try Holes" if tree == "insertion" else "Estimate Yaws"
    assert expected in dots[0].read_text()
