"""The evaluations' progress bar: on a terminal only, with the running rate and the cell."""

from __future__ import annotations

import io
import sys
from pathlib import Path
from typing import Any

import pytest
from tqdm import tqdm

from bt_insert.config import Config
from bt_insert.eval.e2e import EpisodeSummary, episode_config, episode_specs, run_episode_jobs
from bt_insert.eval.progress import progress_bar, progress_note


class Terminal(io.StringIO):
    """A standard error that says it is a terminal."""

    def isatty(self) -> bool:
        return True


def test_the_note_names_the_episode_with_its_cell_and_the_rate() -> None:
    assert progress_note("acc-0.8_flip-0.1/episodes/p03-hdmi", 3, 4, "inserted") == (
        "acc-0.8_flip-0.1/p03-hdmi  inserted 3/4 (75 %)"
    )
    assert progress_note("episodes/p00-usb-a", 0, 1, "as documented") == (
        "p00-usb-a  as documented 0/1 (0 %)"
    )


def test_the_bar_shows_on_a_terminal_only(monkeypatch: pytest.MonkeyPatch) -> None:
    def shown(progress: bool) -> bool:
        # A closed bar reads disabled: ask while it is open.
        with progress_bar(3, "e2e", progress) as bar:
            bar.update(1)
            return not bar.disable

    log = io.StringIO()
    monkeypatch.setattr(sys, "stderr", log)
    assert not shown(progress=True) and log.getvalue() == ""
    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    assert not shown(progress=False) and terminal.getvalue() == ""
    assert shown(progress=True) and "e2e" in terminal.getvalue()


def test_each_judged_episode_updates_the_rate(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import bt_insert.factory

    # Episodes that cannot build their cell are judged at once (outcome error).
    def build_cell(config: Config, **kwargs: Any) -> Any:
        raise ZeroDivisionError("a driver bug")

    monkeypatch.setattr(bt_insert.factory, "build_cell", build_cell)
    specs = episode_specs("nuc-backpanel", 1, 3, ["usb-c", "dc-jack"])
    episodes = [
        (episode_config(Config(), "nuc-backpanel", spec, "default", None), spec, tmp_path / s)
        for spec, s in ((spec, spec.folder) for spec in specs)
    ]
    notes: list[str] = []
    bar = tqdm(total=len(episodes), file=io.StringIO())

    def record(index: int, summary: EpisodeSummary) -> None:
        notes.append(summary.outcome)

    run_episode_jobs(episodes, 1, record, bar)
    assert notes == ["error", "error"]
    assert bar.postfix == progress_note(specs[-1].folder, 0, 2, "inserted")
    assert bar.n == 2


@pytest.mark.episode
@pytest.mark.parametrize("quiet", [False, True])
def test_eval_e2e_shows_the_bar_on_a_terminal_unless_quiet(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, quiet: bool
) -> None:
    from three_holes import THREE_HOLES

    from bt_insert.cli import main

    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    args = ["eval", "e2e", "--scene", THREE_HOLES, "--placements", "1", "--peg", "hdmi"]
    args += ["--preset", "ideal", "--out", str(tmp_path / "e2e")]
    assert main(args + (["--quiet"] if quiet else [])) == 0
    shown = terminal.getvalue()
    if quiet:
        assert shown == ""
    else:
        assert "e2e: 100%" in shown and "p00-hdmi  inserted 1/1 (100 %)" in shown
