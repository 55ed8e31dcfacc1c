"""The terminal summary names holes only from the simulator's truth."""

from __future__ import annotations

from bt_insert.errors import Outcome
from bt_insert.runner import EpisodeResult, format_summary


def _result(ground_truth: dict[str, object] | None) -> EpisodeResult:
    return EpisodeResult(
        outcome=Outcome.INSERTED,
        reason="peg inserted",
        attempts=[],
        chosen_hole=4,
        ticks=10,
        clock_s=1.0,
        wall_s=1.0,
        ground_truth=ground_truth,
    )


def test_summary_reports_the_truth_beside_the_claim() -> None:
    truth = {"hole_names": ["a", "b"], "peg_hole": "star", "inserted_hole": None}
    text = format_summary(_result(truth))
    assert "chosen hole: detected hole 4" in text
    assert "simulator truth: the peg mates with star; it is in no hole" in text


def test_summary_names_the_hole_the_peg_is_in() -> None:
    truth = {"peg_hole": "star", "inserted_hole": "star"}
    assert "it is inserted in star" in format_summary(_result(truth))


def test_summary_on_a_real_cell_has_no_truth_line() -> None:
    assert "simulator truth" not in format_summary(_result(None))
