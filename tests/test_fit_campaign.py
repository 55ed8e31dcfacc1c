"""The insertion verdict against every opening: wrong holes and wrong yaws never pass."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bt_insert.config import Config
from bt_insert.eval.fit_campaign import (
    campaign_config,
    plan_trials,
    run_planned,
    run_trial,
    summarise,
)
from bt_insert.sim.scene import Scene
from bt_insert.sim.scene_file import load_scene

CONFIG = campaign_config(Config())


@pytest.fixture(scope="module")
def nuc() -> Scene:
    return load_scene("nuc-backpanel", seed=3)


@pytest.mark.episode
def test_a_usb_c_plug_in_the_rj45_opening_reaches_the_probe_and_is_rejected(nuc: Scene) -> None:
    verified = []
    for seed in range(4):
        trial = run_trial(
            nuc, nuc.peg("usb-c"), nuc.hole("rj45"), 0, CONFIG, np.random.default_rng(seed)
        )
        assert not trial.accepted and not trial.seated, trial
        verified += [trial] if trial.ended == "verify" else []
    # It sinks to its own seated depth there: only the probe can tell.
    assert verified, "the plug never reached the verdict"
    for trial in verified:
        assert trial.depth_mm == pytest.approx(nuc.peg("usb-c").seated_depth_mm, abs=0.5)
        assert "held by walls" not in trial.reason


@pytest.mark.episode
@pytest.mark.parametrize("peg", ["hdmi", "usb-a", "usb-c", "rj45", "dc-jack"])
def test_every_plug_seated_in_its_mate_is_accepted(nuc: Scene, peg: str) -> None:
    # The drawn offset may leave the short spiral short of the opening: the verdict is
    # what is under test, so the first seed that reaches it is taken.
    for seed in range(4):
        trial = run_trial(nuc, nuc.peg(peg), nuc.hole(peg), 0, CONFIG, np.random.default_rng(seed))
        if trial.ended == "verify":
            break
    assert trial.seated and trial.accepted, trial
    assert trial.fit_play_mm is not None and trial.max_play_mm is not None
    assert trial.fit_axes_deg == (0.0, 90.0, 45.0, 135.0)
    assert all(
        p is not None and p <= limit
        for p, limit in zip(trial.fit_play_mm, trial.max_play_mm, strict=True)
    )


def test_a_round_plug_in_the_square_it_fits_is_rejected_along_the_diagonals() -> None:
    # The printed circle fits the printed square as closely as its round mate along the
    # square's sides, and travels 1.41 times as far along its diagonals: the square's
    # corners are free. Its mate's free set is a disc, as wide along every axis.
    printed = load_scene("printed", seed=3)
    circle, square = printed.peg("circle"), printed.hole("square")
    verified = []
    for seed in range(3):
        trial = run_trial(printed, circle, square, 0, CONFIG, np.random.default_rng(seed))
        assert not trial.accepted and not trial.seated, trial
        verified += [trial] if trial.ended == "verify" else []
    for trial in verified:
        assert trial.depth_mm == pytest.approx(circle.seated_depth_mm, abs=0.5)
    # Those whose every wall was met (a leg that met none is rejected as free).
    measured = [t for t in verified if t.fit_play_mm is not None and None not in t.fit_play_mm]
    assert measured, "no attempt reached the verdict with every wall met"
    for trial in measured:
        assert trial.max_play_mm is not None
        sides = [p for p in trial.fit_play_mm[:2] if p is not None]
        diagonals = [p for p in trial.fit_play_mm[2:] if p is not None]
        assert max(sides) <= trial.max_play_mm[0] < min(diagonals), trial
        assert trial.reason.startswith("too loose for a mate along tool"), trial.reason


@pytest.mark.episode
@pytest.mark.parametrize(("scene", "trials"), [("nuc-backpanel", 40), ("printed", 16)])
def test_accepted_only_when_seated_in_a_mate(scene: str, trials: int) -> None:
    loaded = load_scene(scene, seed=11)
    results = [run_planned(loaded, plan, CONFIG) for plan in plan_trials(loaded, trials, 11)]
    summary = summarise(results)
    assert summary["trials"] == trials
    assert summary["false_successes"] == 0, summary["false_success_trials"]
    # Most combinations are wrong holes or yaws: the campaign is adversarial.
    assert sum(not r.mate for r in results) > trials // 2


@pytest.mark.episode
def test_eval_fit_on_the_command_line_writes_its_results(tmp_path: Path) -> None:
    out = tmp_path / "fit"
    command = [sys.executable, "-m", "bt_insert.cli", "eval", "fit", "--scene", "nuc-backpanel"]
    done = subprocess.run(
        [*command, "--trials", "3", "--out", str(out)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert "false successes 0" in done.stdout
    results = json.loads((out / "results.json").read_text())
    assert results["trials"] == 3 and len(results["trials_run"]) == 3
    bad = subprocess.run([*command, "--trials", "0", "--out", str(out)], capture_output=True)
    assert bad.returncode == 2
