"""End-to-end benchmark: judging attempts against the truth, the summary, and real runs."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bt_insert.config import Config
from bt_insert.errors import InputError
from bt_insert.eval.e2e import (
    AttemptVerdict,
    EpisodeSummary,
    Tolerances,
    confirm_insertion,
    episode_specs,
    final_cause,
    judge_attempt,
    nearest_hole,
    run_e2e,
    summarise,
)
from bt_insert.records import AttemptRecord
from bt_insert.sim.scene import Scene, yaw_error_deg
from bt_insert.sim.scene_file import load_scene


@pytest.fixture(scope="module")
def scene() -> Scene:
    return load_scene("nuc-backpanel", seed=5)


def _attempt(
    scene: Scene, hole: str, yaw_offset_deg: float, outcome: str, dx: float = 0.0
) -> AttemptRecord:
    placed = scene.hole(hole)
    x, y = placed.xy
    return AttemptRecord(
        hole_rank=0,
        hole_index=placed.index,
        yaw_rank=0,
        world_yaw=placed.yaw + math.radians(yaw_offset_deg),
        target_xyz=(float(x) + dx, float(y), placed.top_z),
        outcome=outcome,
    )


def test_yaw_error_respects_symmetry() -> None:
    keyed, half_turn = 2 * math.pi, math.pi
    assert yaw_error_deg(math.radians(180), 0.0, keyed) == pytest.approx(180.0)
    assert yaw_error_deg(math.radians(180), 0.0, half_turn) == pytest.approx(0.0, abs=1e-9)
    assert yaw_error_deg(math.radians(95), 0.0, half_turn) == pytest.approx(85.0)
    assert yaw_error_deg(math.radians(-350), 0.0, keyed) == pytest.approx(10.0)
    assert yaw_error_deg(1.234, 0.0, 0.0) == 0.0


def test_nearest_hole_and_far_targets(scene: Scene) -> None:
    usb_a = scene.hole("usb-a")
    assert nearest_hole(scene, usb_a.xy + np.array([1.0, -0.5])) == "usb-a"
    assert nearest_hole(scene, scene.plate.T_world_plate[:2, 3] + np.array([0.0, 25.0])) is None


def test_judge_attempt_causes(scene: Scene) -> None:
    assert judge_attempt(_attempt(scene, "rj45", 0.0, "inserted"), scene, "rj45").cause is None
    wrong_hole = judge_attempt(_attempt(scene, "usb-c", 0.0, "spiral"), scene, "usb-a")
    assert (wrong_hole.hole, wrong_hole.cause) == ("usb-c", "identification")
    flipped = judge_attempt(_attempt(scene, "rj45", 180.0, "spiral"), scene, "rj45")
    assert flipped.cause == "yaw" and flipped.yaw_error_deg == pytest.approx(180.0)
    # USB-C is symmetric under a half turn: flipped is still right, so the spiral failed.
    assert (
        judge_attempt(_attempt(scene, "usb-c", 180.0, "contact"), scene, "usb-c").cause == "spiral"
    )
    # In the hole, but the push did not seat it (or it failed the check): whatever the yaw.
    for step in ("seat", "verify"):
        assert judge_attempt(_attempt(scene, "dc-jack", 90.0, step), scene, "dc-jack").cause == (
            "seating"
        )
    # A peg may mate several holes: any of them is right.
    either = judge_attempt(_attempt(scene, "usb-c", 0.0, "inserted"), scene, ("usb-a", "usb-c"))
    assert either.cause is None
    assert judge_attempt(_attempt(scene, "hdmi", 0.0, "safety"), scene, "hdmi").cause == "safety"
    inserted_elsewhere = judge_attempt(_attempt(scene, "usb-a", 0.0, "inserted"), scene, "usb-c")
    assert inserted_elsewhere.cause == "identification"
    # The peg sits turned in the gripper: the tool yaw that mates changes with it.
    turned = _attempt(scene, "hdmi", -90.0, "inserted")
    assert judge_attempt(turned, scene, "hdmi", grasp_yaw=math.radians(90.0)).cause is None


def test_judge_attempt_uses_the_truth_of_where_the_peg_stood(scene: Scene) -> None:
    tolerances = Tolerances(spiral_radius_mm=5.0)
    attempt = _attempt(scene, "rj45", 0.0, "spiral")

    def truth(yaw: float, offset: float, hole: str = "rj45") -> dict[str, object]:
        return {
            "hole": hole,
            "insertion_yaw_error_deg": yaw,
            "insertion_offset_mm": offset,
            "capture_mm": 0.55,
            "capture_yaw_deg": 5.0,
        }

    # A hypothesis 8 degrees off was once filed under the spiral (below 20 degrees);
    # the hole's lead-in turns the peg by 5 at most, so it is a yaw failure.
    assert judge_attempt(attempt, scene, "rj45", 0.0, truth(8.0, 1.0), tolerances).cause == "yaw"
    judged = judge_attempt(attempt, scene, "rj45", 0.0, truth(2.0, 6.0), tolerances)
    assert (judged.cause, judged.insertion_offset_mm) == ("localisation", 6.0)
    assert judge_attempt(attempt, scene, "rj45", 0.0, truth(2.0, 5.3), tolerances).cause == (
        "spiral"
    )
    # A truth about another hole is not this attempt's: the hypothesis rule applies.
    other = truth(8.0, 9.0, hole="hdmi")
    assert judge_attempt(attempt, scene, "rj45", 0.0, other, tolerances).cause == "spiral"


def _verdict(hole: str | None, cause: str | None) -> AttemptVerdict:
    return AttemptVerdict(hole, 0, 0.0, "spiral" if cause else "inserted", cause)


def test_final_cause_after_retries() -> None:
    assert final_cause([], "not_inserted", "rj45") == "detection"
    assert (
        final_cause([_verdict("usb-a", "identification")] * 2, "not_inserted", "usb-c")
        == "identification"
    )
    assert (
        final_cause([_verdict("rj45", "yaw"), _verdict("rj45", "yaw")], "not_inserted", "rj45")
        == "yaw"
    )
    mixed = [
        _verdict("rj45", "yaw"),
        _verdict("rj45", "spiral"),
        _verdict("hdmi", "identification"),
    ]
    assert final_cause(mixed, "not_inserted", "rj45") == "spiral"
    furthest = [_verdict("rj45", "yaw"), _verdict("rj45", "localisation")]
    assert final_cause(furthest, "not_inserted", "rj45") == "localisation"
    assert final_cause([*furthest, _verdict("rj45", "seating")], "x", "rj45") == "seating"
    assert (
        final_cause([_verdict("rj45", "yaw"), _verdict("rj45", "safety")], "safety_abort", "rj45")
        == "safety"
    )
    assert final_cause([_verdict("b", "seating")], "not_inserted", ("a", "b")) == "seating"


def _episode(
    peg: str, first: bool, success: bool, causes: list[str | None], clock: float
) -> EpisodeSummary:
    verdicts = [_verdict(peg, c) for c in causes]
    return EpisodeSummary(
        placement=0,
        seed=0,
        peg=peg,
        outcome="inserted" if success else "not_inserted",
        success=success,
        first_attempt=first,
        attempts=verdicts,
        first_cause=None if first else causes[0] if causes else "detection",
        final_cause=None if success else final_cause(verdicts, "not_inserted", peg),
        clock_s=clock,
        reason="",
    )


def test_summary_counts_by_hand() -> None:
    episodes = [
        _episode("hdmi", True, True, [None], 10.0),
        _episode("hdmi", False, True, ["yaw", None], 20.0),
        _episode("rj45", False, False, ["yaw", "yaw"], 30.0),
        _episode("rj45", False, False, [], 4.0),
    ]
    summary = summarise(episodes)
    assert (
        summary["n_episodes"],
        summary["first_attempt_success"],
        summary["success_with_retries"],
    ) == (4, 1, 2)
    assert summary["first_attempt_rate"] == 0.25 and summary["with_retries_rate"] == 0.5
    assert summary["per_connector"]["hdmi"] == {
        "episodes": 2,
        "first_attempt": 1,
        "with_retries": 2,
        "failures": {},
    }
    assert summary["per_connector"]["rj45"]["failures"] == {"yaw": 1, "detection": 1}
    breakdown = summary["failure_breakdown"]
    assert breakdown["first_attempt"]["yaw"] == 2 and breakdown["first_attempt"]["detection"] == 1
    assert breakdown["after_retries"]["yaw"] == 1 and breakdown["failed_attempts"]["yaw"] == 3
    assert summary["mean_sim_time_s"] == 16.0 and summary["mean_sim_time_inserted_s"] == 15.0
    assert summary["mean_attempts"] == 1.25


def test_episode_specs_are_placement_major_and_checked() -> None:
    specs = episode_specs("nuc-backpanel", 2, 7)
    assert len(specs) == 10 and [s.index for s in specs] == list(range(10))
    assert specs[0].seed == specs[4].seed == 7000 and specs[5].seed == 7001
    assert [s.peg for s in specs[:5]] == ["hdmi", "usb-a", "usb-c", "rj45", "dc-jack"]
    assert specs[6].folder == "p01-usb-a"
    with pytest.raises(InputError, match="has no pegs \\['vga'\\]"):
        episode_specs("nuc-backpanel", 1, 0, ["vga"])
    with pytest.raises(InputError, match="--placements must be >= 1"):
        episode_specs("nuc-backpanel", 0, 0)


@pytest.mark.episode
def test_two_workers_give_the_results_of_one(tmp_path: Path) -> None:
    # Two pegs side by side in two processes; one of them again alone in this process. On
    # this placement both insert at the first attempt, each after its seating push.
    parallel, files = run_e2e(
        tmp_path / "two", placements=1, seed=2, pegs=["dc-jack", "rj45"], workers=2, progress=False
    )
    assert parallel["n_episodes"] == 2 and set(parallel["per_connector"]) == {"dc-jack", "rj45"}
    assert 0 <= parallel["first_attempt_success"] <= parallel["success_with_retries"] <= 2
    assert parallel["mean_sim_time_s"] > 0
    # Every episode's error budget holds what the executive measured: the plugs here need
    # their seating push, which stays below the force limit.
    budget = parallel["error_budget"]
    for episode in parallel["episodes"]:
        if episode["success"]:
            assert episode["error_budget"]["seating_force_n"] >= 5.0
            assert episode["error_budget"]["peak_force_n"] < Config().safety.max_force_n
    if parallel["success_with_retries"]:
        assert budget["seating_force_n"]["n"] >= 1 and budget["seating_force_n"]["median"] > 5.0
    for role in ("results", "success_by_connector", "failure_breakdown", "error_budget"):
        assert files[role].is_file()
    assert parallel["preset"] == "realistic" and parallel["noise"] == "realistic"
    localisation = parallel["error_budget"]["localisation_error_mm"]
    assert localisation["n"] == 2 and 0 <= localisation["median"] <= localisation["max"]
    assert (tmp_path / "two" / "episodes" / "p00-rj45" / "summary.json").is_file()
    _, alone_files = run_e2e(
        tmp_path / "one", placements=1, seed=2, pegs=["dc-jack"], progress=False
    )
    alone = json.loads(alone_files["results"].read_text())
    saved = json.loads(files["results"].read_text())
    assert _without_wall_time(saved["episodes"][0]) == _without_wall_time(alone["episodes"][0])
    assert saved["per_connector"]["dc-jack"] == alone["per_connector"]["dc-jack"]


def _without_wall_time(value: Any) -> Any:
    # Everything an episode reports but the wall-clock durations must repeat exactly.
    if isinstance(value, dict):
        return {k: _without_wall_time(v) for k, v in value.items() if "wall" not in k}
    if isinstance(value, list):
        return [_without_wall_time(v) for v in value]
    return value


def test_figures_from_a_summary(tmp_path: Path) -> None:
    import cv2

    from bt_insert.eval.e2e import CAUSES
    from bt_insert.eval.figures import plot_failure_breakdown, plot_success_by_connector

    episodes = [
        _episode("hdmi", True, True, [None], 1.0),
        _episode("rj45", False, False, ["yaw"], 2.0),
    ]
    per = summarise(episodes)["per_connector"]
    bars = plot_success_by_connector(
        {k: v["first_attempt"] for k, v in per.items()},
        {k: v["with_retries"] for k, v in per.items()},
        {k: v["episodes"] for k, v in per.items()},
        tmp_path / "bars.png",
    )
    causes = plot_failure_breakdown({"first attempt": {"yaw": 1}}, CAUSES, tmp_path / "causes.png")
    for path in (bars, causes):
        image = cv2.imread(str(path))
        assert image is not None and image.shape[1] > 300


def test_an_episode_that_stops_on_an_error_is_recorded(tmp_path: Path) -> None:
    from bt_insert.config import Config, with_overrides
    from bt_insert.eval.e2e import EpisodeSpec, run_one

    spec = EpisodeSpec(index=0, placement=0, seed=0, peg="vga")
    summary = run_one(with_overrides(Config(), {"sim.peg": "vga"}), spec, tmp_path)
    assert (summary.outcome, summary.success, summary.final_cause) == ("error", False, "error")
    assert "InputError" in summary.reason and "'vga'" in summary.reason
    assert summarise([summary])["failure_breakdown"]["after_retries"]["error"] == 1


@pytest.mark.episode
def test_a_crashing_episode_is_isolated_and_results_are_written_as_they_come(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import bt_insert.factory

    real_build_cell = bt_insert.factory.build_cell
    seen_on_disk: list[dict[str, Any]] = []

    def build_cell(config: Config, **kwargs: Any) -> Any:
        if config.sim.peg == "usb-c":
            raise ZeroDivisionError("a driver bug")
        # By the second episode, results.json already holds the first one.
        seen_on_disk.append(json.loads((tmp_path / "results.json").read_text()))
        return real_build_cell(config, **kwargs)

    monkeypatch.setattr(bt_insert.factory, "build_cell", build_cell)
    # The ideal cell: the crash and the results file are under test, not the insertion.
    results, files = run_e2e(
        tmp_path, placements=1, seed=3, pegs=["usb-c", "dc-jack"], preset="ideal", progress=False
    )
    (partial,) = seen_on_disk
    assert partial["complete"] is False and partial["episodes_done"] == 1
    assert partial["episodes"][0]["outcome"] == "error"
    assert results["complete"] is True and results["n_episodes"] == 2
    crashed, ran = results["episodes"]
    assert crashed["peg"] == "usb-c" and crashed["final_cause"] == "error"
    assert "ZeroDivisionError: a driver bug" in crashed["reason"] and crashed["exit_code"] == 4
    assert ran["peg"] == "dc-jack" and ran["outcome"] != "error"
    assert json.loads(files["results"].read_text()) == results


def test_the_error_budget_is_summarised_and_drawn(tmp_path: Path) -> None:
    import cv2

    from bt_insert.eval.e2e import budget_samples
    from bt_insert.eval.figures import plot_error_budget

    episodes = [_episode("hdmi", True, True, [None], 1.0) for _ in range(20)]
    for k, episode in enumerate(episodes):
        episode.error_budget = {
            "hole": "hdmi",
            "localisation_error_mm": float(k),
            "in_hand_yaw_error_deg": None if k % 2 else 0.5,
            "peak_force_n": None,
        }
    stats = summarise(episodes)["error_budget"]
    assert stats["localisation_error_mm"] == {"n": 20, "median": 9.5, "p95": 18.05, "max": 19.0}
    assert stats["in_hand_yaw_error_deg"]["n"] == 10
    assert stats["peak_force_n"] == {"n": 0, "median": None, "p95": None, "max": None}
    figure = plot_error_budget(budget_samples(episodes), tmp_path / "budget.png")
    image = cv2.imread(str(figure))
    assert image is not None and image.shape[1] > 600


def test_an_insertion_the_truth_does_not_confirm_is_a_false_success() -> None:
    tried = [_verdict("hdmi", "spiral"), AttemptVerdict("hdmi", 1, 0.5, "inserted", None)]
    confirmed, success = confirm_insertion(tried, "inserted", "hdmi", "hdmi")
    assert success and confirmed == tried
    for truth in (None, "rj45"):
        judged, success = confirm_insertion(tried, "inserted", truth, "hdmi")
        assert not success and [v.cause for v in judged] == ["spiral", "false_success"]
        assert final_cause(judged, "inserted", "hdmi") == "false_success"
    assert confirm_insertion(tried[:1], "not_inserted", None, "hdmi") == (tried[:1], False)


@pytest.mark.episode
def test_sequential_episodes_learn_corrections_and_repeat_on_any_worker_count(
    tmp_path: Path,
) -> None:
    """A placement's pegs in a row on one cell: each begins from the corrections file the
    earlier verified insertions left, the file is kept with each episode, and two workers
    give what one gives."""
    from three_holes import THREE_HOLES

    runs = {
        workers: run_e2e(
            tmp_path / f"w{workers}",
            scene=THREE_HOLES,
            placements=1,
            seed=3,
            pegs=["hdmi", "dc-jack"],
            preset="ideal",
            workers=workers,
            progress=False,
            sequential=True,
        )[0]
        for workers in (1, 2)
    }
    one, two = runs[1], runs[2]
    assert one["mode"] == "sequential"
    assert _without_wall_time(one["episodes"]) == _without_wall_time(two["episodes"])
    first, second = one["episodes"]
    assert first["corrections_samples"] == 0
    assert second["corrections_samples"] == (1 if first["success"] else 0)
    kept = json.loads(
        (tmp_path / "w1" / "episodes" / "p00-dc-jack" / "corrections.json").read_text()
    )
    assert kept["runs"] == 2
    assert len(kept["samples"]) == first["success"] + second["success"]
    summary = json.loads(
        (tmp_path / "w1" / "episodes" / "p00-dc-jack" / "summary.json").read_text()
    )
    assert summary["corrections"]["used"]["samples"] == second["corrections_samples"]
    assert "closed_loop" in one and one["closed_loop"]["phase_clock_s"]
