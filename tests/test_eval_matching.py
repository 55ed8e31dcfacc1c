"""Matching benchmark: metrics on hand-computed cases, variants, and a run on drawn photos."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from bt_insert.errors import InputError
from bt_insert.eval.dataset import write_category
from bt_insert.eval.matching import (
    CategoryResult,
    MatchingReport,
    rank_of,
    ranking_for,
    run_matching,
    scoring_setup,
    top_k_hits,
)
from bt_insert.scoring.answer import Answer
from bt_insert.views import View, ViewPair

Y, N = True, False


def _answers(*pairs: tuple[bool, float]) -> list[Answer]:
    return [Answer(yes, p) for yes, p in pairs]


def _hand_result() -> CategoryResult:
    # peg0: Y.9 N.8 Y.6 -> ranking [0, 2, 1], truth 0 -> first.
    # peg1: N.9 N.6 N.7 -> ranking [1, 2, 0], truth 0 -> third.
    # peg2: Y.7 Y.8 N.99 -> ranking [1, 0, 2], truth 0 -> second.
    answers = [
        _answers((Y, 0.9), (N, 0.8), (Y, 0.6)),
        _answers((N, 0.9), (N, 0.6), (N, 0.7)),
        _answers((Y, 0.7), (Y, 0.8), (N, 0.99)),
    ]
    rankings = [ranking_for(a, "probability") for a in answers]
    return CategoryResult(
        "toys", ["h0", "h1", "h2"], ["p0", "p1", "p2"], [0, 0, 0], answers, rankings
    )


def test_rankings_and_top_k_by_hand() -> None:
    result = _hand_result()
    assert result.rankings == [[0, 2, 1], [1, 2, 0], [1, 0, 2]]
    assert [rank_of(r, 0) for r in result.rankings] == [0, 2, 1]
    assert (result.top_k(1), result.top_k(2), result.top_k(3)) == (1, 2, 3)


def test_top_k_counts_missing_truth_as_miss_and_checks_arguments() -> None:
    assert top_k_hits([[], [2], [0, 1]], [0, 2, 1], 1) == 1
    assert top_k_hits([[], [2], [0, 1]], [0, 2, 1], 2) == 2
    assert rank_of([], 3) is None
    with pytest.raises(ValueError, match="k must be >= 1"):
        top_k_hits([[0]], [0], 0)
    with pytest.raises(ValueError, match="2 rankings but 1 truths"):
        top_k_hits([[0], [1]], [0], 1)


def test_no_probability_rule_needs_exactly_one_yes() -> None:
    assert ranking_for(_answers((N, 0.9), (Y, 0.6), (N, 0.7)), "exactly-one-yes") == [1]
    assert ranking_for(_answers((Y, 0.9), (Y, 0.6)), "exactly-one-yes") == []
    assert ranking_for(_answers((N, 0.9), (N, 0.6)), "exactly-one-yes") == []


def test_table_rows_and_json() -> None:
    report = MatchingReport("synthetic", "default", "two", "probability", [_hand_result()])
    assert report.table_rows() == [
        {"method": "default two top-1", "toys": "1/3"},
        {"method": "default two top-3", "toys": "3/3"},
    ]
    lines = report.format_table().splitlines()
    assert lines[0].split() == ["method", "toys", "(3)"]
    assert lines[1].endswith("1/3") and lines[2].endswith("3/3")
    data = report.to_dict()["categories"]["toys"]
    assert data["top1"] == 1 and data["pegs"][1]["rank_of_truth"] == 2
    assert data["pegs"][2]["ranking"] == ["h1", "h0", "h2"]
    ablation = MatchingReport("synthetic", "vlm", "noprob", "exactly-one-yes", [_hand_result()])
    assert [row["method"] for row in ablation.table_rows()] == ["vlm noprob top-1"]


def test_variants_map_to_scoring_and_refuse_what_needs_a_model() -> None:
    config, rule = scoring_setup("vlm", "cross")
    assert (config.scorer, config.variant, rule) == ("vlm", "cross", "probability")
    config, rule = scoring_setup("remote", "noprob")
    assert (config.scorer, config.variant, rule) == ("remote", "two", "exactly-one-yes")
    config, _ = scoring_setup("vlm", "feature")
    assert config.scorer == "feature"
    config, rule = scoring_setup("default", "noprob")
    assert (config.scorer, rule) == ("default", "exactly-one-yes")
    for variant in ("cross", "angled", "three", "name", "feature"):
        with pytest.raises(InputError, match=f"--variant {variant} needs a vision-language model"):
            scoring_setup("default", variant)
    with pytest.raises(InputError, match="use --scorer vlm"):
        scoring_setup("remote", "name")
    with pytest.raises(InputError, match="unknown variant"):
        scoring_setup("vlm", "four")


def _photo(shape: str, peg: bool, kind: str) -> View:
    """A drawn "photo": a bright peg tip on black, or a dark opening in a grey plate."""
    size = 96
    image = np.full((size, size, 3), 20 if peg else 170, np.uint8)
    colour = (210, 210, 210) if peg else (40, 40, 40)
    c = size // 2
    if shape == "square":
        cv2.rectangle(image, (c - 18, c - 18), (c + 18, c + 18), colour, -1)
    elif shape == "circle":
        cv2.circle(image, (c, c), 20, colour, -1)
    elif shape == "triangle":
        cv2.fillPoly(
            image, [np.array([[c, c - 22], [c + 22, c + 16], [c - 22, c + 16]], np.int32)], colour
        )
    else:
        cv2.rectangle(image, (c - 26, c - 8), (c + 26, c + 8), colour, -1)
    if kind == "angled":
        image = np.asarray(cv2.resize(image[10:-10], (size, size)), dtype=np.uint8)
    return View(image=image, kind=kind)  # type: ignore[arg-type]


def test_run_on_drawn_photos_writes_results_and_figures(tmp_path: Path) -> None:
    shapes = ["square", "circle", "triangle", "bar"]
    pegs = {s: ViewPair(_photo(s, True, "cross"), _photo(s, True, "angled")) for s in shapes}
    holes = {
        f"hole-{s}": ViewPair(_photo(s, False, "cross"), _photo(s, False, "angled")) for s in shapes
    }
    write_category(tmp_path / "data", "drawn", pegs, holes, {s: f"hole-{s}" for s in shapes})
    report, files = run_matching(tmp_path / "data", out_dir=tmp_path / "out", progress=False)
    (result,) = report.categories
    assert result.n == 4 and result.top_k(1) == 4
    saved = json.loads(files["results"].read_text())
    assert saved["categories"]["drawn"]["top1"] == 4 and saved["scorer"] == "default"
    image = cv2.imread(str(files["confusion_drawn"]))
    assert image is not None and image.shape[0] > 200 and image.shape[1] > 200


def test_vlm_variants_run_on_a_tiny_model(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    from tiny_vlm import build_tiny_llava_onevision

    from bt_insert.config import ScoringConfig, VLMConfig

    model = build_tiny_llava_onevision(tmp_path / "model")
    scoring = ScoringConfig(vlm=VLMConfig(model_path=str(model), device="cpu", dtype="float32"))
    shapes = ["square", "circle", "bar"]
    pegs = {s: ViewPair(_photo(s, True, "cross"), _photo(s, True, "angled")) for s in shapes}
    holes = {s: ViewPair(_photo(s, False, "cross"), _photo(s, False, "angled")) for s in shapes}
    write_category(tmp_path / "data", "drawn", pegs, holes, {s: s for s in shapes})
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for variant in ("cross", "feature", "noprob"):
            report, _ = run_matching(
                tmp_path / "data", scorer="vlm", variant=variant, scoring=scoring, progress=False
            )
            (result,) = report.categories
            assert [len(row) for row in result.answers] == [3, 3, 3]
            limit = 1 if variant == "noprob" else 3
            assert all(len(ranking) <= limit for ranking in result.rankings)
        # Photos have no depth sidecar, so the three-view prompt cannot be built.
        with pytest.raises(InputError, match="depth"):
            run_matching(
                tmp_path / "data", scorer="vlm", variant="three", scoring=scoring, progress=False
            )
    finally:
        torch.set_num_threads(threads)
