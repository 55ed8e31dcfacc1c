"""Exit 0 means seated in a mating hole: whole-tree runs judged against the simulator's truth.

The executive only sees the cell (tool pose, F/T, images); these tests compare what it
claims with what the simulator knows: a peg partly in a wrong opening, a decoy that mates
nothing, two identical receptacles, a push too weak to seat the plug, and many seeded
episodes that must never claim an insertion the truth denies.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import py_trees
import pytest

from bt_insert.config import Config, with_overrides
from bt_insert.errors import Outcome
from bt_insert.factory import build_cell
from bt_insert.runner import EpisodeResult, build_services, run_tree
from bt_insert.scoring.factory import build_scorer
from bt_insert.testing import DemotingScorer
from bt_insert.trees.insertion import create_root

DATA = Path(__file__).parent / "data"

SHORT_SPIRAL = {"insertion.spiral.max_radius_mm": 2.0, "insertion.spiral.turns": 4.0}
"""The spiral is not what these tests are about: a short one keeps them fast."""


def episode_config(
    scene: str, peg: str, seed: int = 1, preset: str = "ideal", **overrides: Any
) -> Config:
    """An episode on a test scene; the ``ideal`` cell unless a preset is named, so the
    behaviour under test is not hidden by calibration and grasp errors."""
    values = {
        "sim.scene": str(DATA / scene),
        "sim.peg": peg,
        "sim.seed": seed,
        "sim.preset": preset,
        **SHORT_SPIRAL,
    }
    values.update(overrides)
    return with_overrides(Config(), values, source="test")


def run(config: Config, out: Path, demote: bool = False) -> EpisodeResult:
    """One episode; ``demote`` swaps the scorer's two best holes, so the wrong one goes first."""
    py_trees.blackboard.Blackboard.clear()
    cell = build_cell(config)
    context = build_services(config, cell)
    if demote:
        context.scorer = DemotingScorer(build_scorer(config.scoring), holes=True)
    return run_tree(create_root(config), context, out)


def seated_in_a_mate(result: EpisodeResult) -> bool:
    truth = result.ground_truth or {}
    return (
        truth.get("inserted_hole") is not None and truth["inserted_hole"] in truth["mating_holes"]
    )


@pytest.mark.episode
def test_a_peg_partly_in_a_wrong_larger_opening_is_never_reported_inserted(
    tmp_path: Path,
) -> None:
    # The mains inlet's shroud is ranked first: the USB-A plug drops 2.4 mm into it and
    # rests on its pins. Before seating and verification this passed as inserted.
    config = episode_config("mains-beside.yaml", "usb-a", **{"insertion.n_id": 1})
    result = run(config, tmp_path / "wrong", demote=True)
    assert result.outcome == Outcome.NOT_INSERTED, result.reason
    names = result.ground_truth["hole_names"]
    assert result.ground_truth["engaged_hole"] in (None, "mains")
    assert result.ground_truth["inserted_hole"] is None
    for attempt in result.attempts:
        assert attempt.outcome in ("seat", "verify", "spiral", "contact"), attempt
    # With the second hole to try, it goes on to the USB-A receptacle and seats there.
    result = run(with_overrides(config, {"insertion.n_id": 2}), tmp_path / "both", demote=True)
    assert result.outcome == Outcome.INSERTED, result.reason
    assert result.ground_truth["inserted_hole"] == "usb-a"
    assert result.attempts[0].outcome != "inserted" and result.attempts[-1].outcome == "inserted"
    assert names == ["usb-a", "mains"]


@pytest.mark.episode
def test_a_decoy_peg_ends_not_inserted(tmp_path: Path) -> None:
    result = run(episode_config("decoy.yaml", "mini-hdmi"), tmp_path)
    assert result.outcome == Outcome.NOT_INSERTED, result.reason
    assert int(result.outcome) == 1
    assert result.ground_truth["mating_holes"] == []
    assert result.ground_truth["inserted_hole"] is None
    assert result.attempts and all(a.outcome != "inserted" for a in result.attempts)
    # It was not forced: the push never went past its bound.
    config = episode_config("decoy.yaml", "mini-hdmi")
    assert max(a.peak_force_n for a in result.attempts) <= config.safety.max_force_n


@pytest.mark.episode
def test_a_peg_entering_either_of_two_identical_holes_succeeds(tmp_path: Path) -> None:
    config = episode_config("twin-usb.yaml", "usb-a-left", seed=3)
    inserted = set()
    for demote in (False, True):
        result = run(config, tmp_path / str(demote), demote=demote)
        assert result.outcome == Outcome.INSERTED, result.reason
        truth = result.ground_truth
        assert truth["mating_holes"] == ["usb-a-left", "usb-a-right"]
        assert truth["inserted_hole"] in truth["mating_holes"]
        inserted.add(truth["inserted_hole"])
    assert inserted == {"usb-a-left", "usb-a-right"}


@pytest.mark.episode
def test_a_push_below_the_seating_force_leaves_the_plug_not_inserted(tmp_path: Path) -> None:
    # The HDMI receptacle takes 8 N to seat its plug; the executive may push only 6.
    weak = episode_config("decoy.yaml", "hdmi", **{"insertion.seat.force_n": 6.0})
    result = run(weak, tmp_path / "weak")
    assert result.outcome == Outcome.NOT_INSERTED, result.reason
    assert result.ground_truth["inserted_hole"] is None
    # It entered the HDMI receptacle and stopped at its spring contacts, 1.5 mm short.
    blocked = [a for a in result.attempts if a.outcome == "seat"]
    assert blocked and all("blocked" in a.reason for a in blocked)
    config = episode_config("decoy.yaml", "hdmi")
    strong = run(config, tmp_path / "strong")
    assert strong.outcome == Outcome.INSERTED, strong.reason
    assert strong.ground_truth["inserted_hole"] == "hdmi"
    attempt = strong.attempts[-1]
    assert attempt.seating_force_n is not None and attempt.seating_force_n >= 8.0
    assert attempt.peak_force_n < config.safety.max_force_n


EPISODES = [
    # scene, peg, seed, wrong hole ranked first, whether the seeded realistic episode ends
    # with the peg seated (pinned: the equivalence below must be tested both ways)
    ("three-holes.yaml", "hdmi", 0, False, False),
    ("three-holes.yaml", "usb-a", 3, True, False),
    ("three-holes.yaml", "dc-jack", 5, True, True),
    ("mains-beside.yaml", "usb-a", 6, False, True),
    ("mains-beside.yaml", "usb-a", 7, True, False),
    ("mains-beside.yaml", "mains", 9, False, True),  # seated since the arm errs by joint
    ("decoy.yaml", "hdmi", 10, False, True),
    ("decoy.yaml", "hdmi", 11, True, True),
    ("decoy.yaml", "mini-hdmi", 13, False, False),
    ("decoy.yaml", "mini-hdmi", 14, True, False),
    ("twin-usb.yaml", "usb-a-left", 15, False, False),
    ("twin-usb.yaml", "usb-a-right", 16, True, True),
    ("twin-usb.yaml", "hdmi", 18, True, True),
]


def test_the_seeded_episodes_cover_both_outcomes() -> None:
    assert {seated for *_, seated in EPISODES} == {True, False}


@pytest.mark.episode
@pytest.mark.parametrize(
    ("scene", "peg", "seed", "demote", "seated"),
    EPISODES,
    ids=[f"{scene.removesuffix('.yaml')}-{peg}-{seed}" for scene, peg, seed, *_ in EPISODES],
)
def test_exit_0_only_when_the_truth_says_seated_in_a_mating_hole(
    tmp_path: Path, scene: str, peg: str, seed: int, demote: bool, seated: bool
) -> None:
    # The realistic cell: calibration, positioning and grasp errors, the D435's depth.
    config = episode_config(scene, peg, seed, preset="realistic")
    result = run(config, tmp_path, demote=demote)
    # A safety abort (exit 3) is a documented end too; what may never happen is exit 0
    # without the truth's agreement, or a seated peg reported otherwise.
    assert result.outcome in (Outcome.INSERTED, Outcome.NOT_INSERTED, Outcome.SAFETY_ABORT)
    truth = seated_in_a_mate(result)
    assert (result.outcome == Outcome.INSERTED) == truth, result.reason
    assert truth == seated, "the seeded episode changed its outcome: update EPISODES"


@pytest.mark.episode
def test_a_usb_c_plug_resting_in_the_rj45_opening_at_its_own_depth_is_not_inserted(
    tmp_path: Path,
) -> None:
    # Seed 9900003 once exited 0: the geometric scorer's second hole was the RJ45 opening,
    # the plug dropped straight in and its overmould came to rest on the opening's lead-in
    # at 6.5 mm, the plug's own seated depth. Only the fit tells it from its mate: the
    # lateral probe climbs the lead-in, where a mate's walls would hold it. Since the arm's
    # error follows its joints that seed never reaches the RJ45 opening; in seed 9900000
    # the scorer ranks it first and the plug drops in at both yaws; the short spiral ends
    # the attempts before them sooner.
    config = with_overrides(
        Config(),
        {"sim.scene": "nuc-backpanel", "sim.peg": "usb-c", "sim.seed": 9900000, **SHORT_SPIRAL},
        source="test",
    )
    result = run(config, tmp_path)
    truth = result.ground_truth
    assert (result.outcome == Outcome.INSERTED) == seated_in_a_mate(result), result.reason
    assert result.outcome != Outcome.INSERTED or truth["inserted_hole"] == "usb-c"
    at_rj45 = [a for a in result.attempts if truth["hole_names"][_true_hole(result, a)] == "rj45"]
    assert at_rj45 and all(a.outcome != "inserted" for a in at_rj45)
    verified = [a for a in at_rj45 if a.outcome == "verify"]
    assert verified and all(
        a.fit_verdict and "held by walls" not in a.fit_verdict for a in verified
    )


def _true_hole(result: EpisodeResult, attempt: Any) -> int:
    """The true hole nearest an attempt's target."""
    holes = result.ground_truth["holes"]
    x, y, _ = attempt.target_xyz
    return min(
        range(len(holes)),
        key=lambda i: (holes[i]["xy_mm"][0] - x) ** 2 + (holes[i]["xy_mm"][1] - y) ** 2,
    )
