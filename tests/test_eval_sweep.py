"""``eval sweep``: the retry study over scorer accuracy and retry depth."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from three_holes import SHORT_SPIRAL

from bt_insert.cli import main
from bt_insert.errors import InputError
from bt_insert.eval.e2e import AttemptVerdict, EpisodeSummary
from bt_insert.eval.sweep import independent_model, run_sweep, sweep_cells
from bt_insert.testing import sim_cell_config


def _episode(peg: str, attempts: list[tuple[str, str | None]], success: bool) -> EpisodeSummary:
    verdicts = [AttemptVerdict(h, 0, 0.0, "spiral" if c else "inserted", c) for h, c in attempts]
    first = bool(verdicts) and verdicts[0].cause is None
    return EpisodeSummary(
        placement=0,
        seed=0,
        peg=peg,
        outcome="inserted" if success else "not_inserted",
        success=success,
        first_attempt=first,
        attempts=verdicts,
        first_cause=None if first else verdicts[0].cause,
        final_cause=None if success else "spiral",
        clock_s=1.0,
        reason="",
    )


def test_the_independent_model_by_hand() -> None:
    episodes = [
        _episode("a", [("a", None)], True),
        _episode("a", [("a", None)], True),
        _episode("a", [("b", "identification"), ("a", None)], True),
        _episode("a", [("a", "yaw"), ("a", None)], True),
        _episode("a", [("a", "spiral"), ("a", "spiral")], False),
    ]
    model = independent_model(episodes, n_id=2, n_se2=2)
    # First attempts: 4 of 5 on the mate, 3 of those 4 at a right yaw, 2 of those 3 in.
    assert (model["p_id"], model["p_yaw"]) == (0.8, 0.75)
    assert model["p_rest"] == pytest.approx(2 / 3, abs=1e-4)
    assert model["first_attempt_rate"] == pytest.approx(0.8 * 0.5, abs=1e-4)
    assert model["with_retries_rate"] == pytest.approx((1 - 0.2**2) * (1 - 0.5**2), abs=1e-4)
    assert independent_model([], 2, 2)["with_retries_rate"] is None


def test_axes_are_checked() -> None:
    assert len(sweep_cells([0.5, 1.0], [0.0], [1, 2, 3], [1, 2])) == 12
    with pytest.raises(InputError, match="--accuracy"):
        sweep_cells([1.2], [0.0], [1], [1])
    with pytest.raises(InputError, match="--n-id: repeated"):
        sweep_cells([1.0], [0.0], [2, 2], [1])
    with pytest.raises(InputError, match="--flip-rate: needs"):
        sweep_cells([1.0], [], [1], [1])


def test_n_se2_beyond_the_candidates_is_bad_input_before_anything_runs(tmp_path: Path) -> None:
    code = main(
        [
            "eval",
            "sweep",
            "--yaw-candidates",
            "rect4",
            "--n-se2",
            "5",
            "--out",
            str(tmp_path / "s"),
        ]
    )
    assert code == 2
    assert not (tmp_path / "s" / "results.json").exists()


@pytest.mark.episode
def test_a_tiny_sweep_recovers_confusions_with_a_second_hole(tmp_path: Path) -> None:
    # The surrogate at accuracy 0 always puts a wrong hole first and ranks the mate second:
    # N_ID = 1 never inserts, N_ID = 2 inserts on the second hole. Accuracy 1 inserts first.
    # The retries are under test, not the search: the spiral gives up on a wrong hole soon.
    results, files = run_sweep(
        tmp_path / "sweep",
        scene="nuc-backpanel",
        placements=1,
        pegs=["hdmi"],
        accuracies=[0.0, 1.0],
        flip_rates=[0.0],
        n_ids=[1, 2],
        n_se2s=[1],
        base=sim_cell_config(**SHORT_SPIRAL),
        preset="ideal",
        progress=False,
    )
    assert results["complete"] and results["cells_done"] == 4
    cells = {
        (c["scoring.surrogate.identification_accuracy"], c["insertion.n_id"]): c
        for c in results["cells"]
    }
    assert cells[(0.0, 1)]["success_with_retries"] == 0
    assert cells[(0.0, 1)]["failure_breakdown"]["after_retries"]["identification"] == 1
    assert cells[(0.0, 2)]["first_attempt_success"] == 0
    assert cells[(0.0, 2)]["success_with_retries"] == 1
    assert cells[(1.0, 1)]["first_attempt_success"] == 1
    assert cells[(1.0, 2)]["independent_model"]["p_id"] == 1.0
    written = json.loads(files["results"].read_text())
    assert written["paper"]["first_attempt"] == [33, 60]
    assert [c["name"] for c in written["cells"]] == [c["name"] for c in results["cells"]]
    for role in ("sweep", "failure_breakdown"):
        assert files[role].stat().st_size > 10_000
    # Every cell's episodes keep their own folder, as eval e2e writes them.
    assert (tmp_path / "sweep" / results["cells"][0]["name"] / "p00-hdmi" / "summary.json").exists()
