"""Whole-tree runs in lockstep time on the simulated cell."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from episodes import FirstTimeRun, WrongYawRun
from py_trees.common import Status
from three_holes import SHORT_SPIRAL, three_holes_config

from bt_insert.cli import main
from bt_insert.config import Config
from bt_insert.errors import Outcome
from bt_insert.factory import build_cell
from bt_insert.geometry import angle_difference
from bt_insert.runner import EpisodeResult, build_services, run_tree
from bt_insert.scoring.factory import build_scorer
from bt_insert.status import read_log
from bt_insert.testing import DemotingScorer
from bt_insert.trees import perception_only
from bt_insert.trees.insertion import create_root


def _run(config: Config, out: Path, **demote: bool) -> tuple[EpisodeResult, object]:
    cell = build_cell(config)
    context = build_services(config, cell)
    if demote:
        context.scorer = DemotingScorer(build_scorer(config.scoring), **demote)
    return run_tree(create_root(config), context, out), cell


def test_correct_hole_first_time_and_files(first_time_run: FirstTimeRun, tmp_path: Path) -> None:
    result, out = first_time_run.result, first_time_run.out
    assert result.outcome == Outcome.INSERTED, result.reason
    assert len(result.attempts) == 1
    names = result.ground_truth["hole_names"]
    assert names[result.chosen_hole] == "hdmi"
    assert result.ground_truth["inserted_hole"] == "hdmi"
    # Rendered files hold every behaviour with its status; the log's last line is final.
    svg = (out / "tree.svg").read_text()
    text = (out / "tree.txt").read_text()
    snaps = read_log(out / "ticks.jsonl")
    last = snaps[-1]
    for node in last["behaviours"].values():
        assert node["name"] in svg and node["name"] in text
        assert node["colour"] in (out / "tree.dot").read_text()
    assert last["behaviours"][last["root"]]["status"] == "SUCCESS"
    assert last["blackboard"]["data"]["/insert/inserted"] == "True"
    assert (out / "tree.png").stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_code"] == 0 and summary["attempts"][0]["outcome"] == "inserted"
    # Any tick of the log redraws through the command line.
    tick = snaps[len(snaps) // 2]["tick"]
    assert (
        main(
            [
                "render",
                str(out / "ticks.jsonl"),
                "--tick",
                str(tick),
                "--out",
                str(tmp_path / "r"),
            ]
        )
        == 0
    )
    redrawn = (tmp_path / "r" / f"tick_{tick}.txt").read_text()
    assert "Insert [*]" in redrawn


@pytest.mark.episode
def test_wrong_hole_ranked_first_leads_to_the_second_hole(tmp_path: Path) -> None:
    config = three_holes_config(**SHORT_SPIRAL)
    result, _ = _run(config, tmp_path, holes=True)
    assert result.outcome == Outcome.INSERTED, result.reason
    names = result.ground_truth["hole_names"]
    first_holes = {a.hole_rank for a in result.attempts if a.outcome != "inserted"}
    assert first_holes == {0}
    assert result.attempts[-1].hole_rank == 1 and names[result.chosen_hole] == "hdmi"
    assert len([a for a in result.attempts if a.hole_rank == 0]) == config.insertion.n_se2


def test_wrong_first_yaw_leads_to_the_second_yaw(wrong_yaw_run: WrongYawRun) -> None:
    result = wrong_yaw_run.result
    assert result.outcome == Outcome.INSERTED, result.reason
    assert [(a.hole_rank, a.yaw_rank) for a in result.attempts] == [(0, 0), (0, 1)]
    assert result.attempts[0].outcome in ("contact", "spiral")
    truth = result.ground_truth["holes"][result.chosen_hole]["yaw_rad"]
    assert abs(math.degrees(angle_difference(result.attempts[1].world_yaw, truth))) < 4.0


@pytest.mark.episode
def test_exhausting_n_id_fails_with_the_reason(tmp_path: Path) -> None:
    config = three_holes_config(insertion__n_id=1, **SHORT_SPIRAL)
    result, _ = _run(config, tmp_path, holes=True)
    assert result.outcome == Outcome.NOT_INSERTED
    assert len(result.attempts) == config.insertion.n_se2
    assert result.reason.startswith("not inserted after 2 attempts")
    assert "spiral" in result.reason or "contact" in result.reason
    assert result.ground_truth["inserted_hole"] is None


@pytest.mark.episode
def test_force_overload_halts_within_a_cycle_and_exits_3(tmp_path: Path) -> None:
    config = three_holes_config()
    cell = build_cell(config)
    context = build_services(config, cell)
    injected: list[float] = []

    def inject(tick: int) -> None:
        from bt_insert import blackboard

        attempts = blackboard.read_value("attempts")
        if not injected and attempts and blackboard.read_value("contact_height_mm") is None:
            cell.ground_truth.inject_force(30.0, 1.0)
            injected.append(cell.clock.now())

    result = run_tree(create_root(config), context, tmp_path, on_tick=inject)
    assert injected
    assert result.outcome == Outcome.SAFETY_ABORT
    assert result.outcome.value == 3
    event = context.loop.safety_fault
    assert event is not None and "force" in event.reason
    sensor_period = 1.0 / config.sim.ft_rate_hz
    assert event.time - injected[0] <= config.cell.cycle_time_s + sensor_period + 1e-9
    assert "safety abort" in result.reason


@pytest.mark.episode
def test_perception_only_tree_dry_run(tmp_path: Path) -> None:
    config = three_holes_config()
    cell = build_cell(config)
    context = build_services(config, cell)
    result = run_tree(perception_only.create_root(config), context, tmp_path, render_every=100)
    assert result.outcome == Outcome.NOT_INSERTED and result.reason == "dry run finished"
    assert not result.attempts
    snapshots = sorted((tmp_path / "snapshots").glob("tick_*.svg"))
    assert len(snapshots) == result.ticks // 100


def test_cli_bad_config_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("insertion:\n  n_id: 0\n")
    assert main(["run", "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "bad.yaml: insertion.n_id" in capsys.readouterr().err
    assert (
        main(["run", "--scene", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o")]) == 2
    )
    assert main(["run", "--render", "every", "x", "--out", str(tmp_path / "o")]) == 2


@pytest.mark.episode
def test_dry_run_skips_hole_ranks_beyond_the_candidates(tmp_path: Path) -> None:
    from bt_insert import blackboard

    # Five ranks asked for, three holes on the plate: ranks 4 and 5 are skipped.
    config = three_holes_config(insertion__n_id=5)
    cell = build_cell(config)
    context = build_services(config, cell)
    root = perception_only.create_root(config)
    result = run_tree(root, context, tmp_path)
    assert result.outcome == Outcome.NOT_INSERTED and result.reason == "dry run finished"
    assert result.behaviour_errors == []
    assert sorted(blackboard.read_value("yaw_hypotheses")) == [0, 1, 2]
    status = {node.name: node.status for node in root.iterate()}
    assert status["No Hole 4"] == status["No Hole 5"] == Status.SUCCESS
    assert status["Estimate Yaw 4"] == status["Estimate Yaw 5"] == Status.INVALID  # never ran


@pytest.mark.episode
def test_the_insertion_corrects_for_the_peg_in_hand(tmp_path: Path) -> None:
    # A perfect cell but for the grasp: 1.4 mm off the tool centre point and turned 2 deg.
    config = three_holes_config(sim__peg_grasp_offset_mm=[1.2, -0.7], sim__peg_grasp_yaw_deg=2.0)
    result, _ = _run(config, tmp_path)
    assert result.outcome == Outcome.INSERTED, result.reason
    assert result.attempts[0].in_hand_corrected
    budget = result.error_budget
    assert budget is not None and budget["hole"] == "hdmi"
    assert budget["in_hand_offset_error_mm"] < 0.1 and budget["in_hand_yaw_error_deg"] < 0.5
    # What is left for contact and spiral is perception's error, not the grasp's.
    assert budget["insertion_offset_mm"] < 0.3 and budget["insertion_yaw_error_deg"] < 0.6
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["error_budget"] == budget
    assert summary["ground_truth"]["errors"]["grasp"]["offset_mm"] == [1.2, -0.7]
