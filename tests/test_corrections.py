"""The cell's corrections file: reading, writing, ageing, and the prior it gives the next hole."""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from bt_insert.config import CorrectionsConfig
from bt_insert.corrections import CellCorrections, CorrectionSample
from bt_insert.errors import InputError

NOW = datetime(2026, 12, 23, 12, 0, tzinfo=UTC)
SETTINGS = CorrectionsConfig(residual_sigma_mm=0.6)


def cell_with(offsets: list[tuple[float, float]], runs: int | None = None) -> CellCorrections:
    record = CellCorrections()
    for number, offset in enumerate(offsets):
        sample = record.sample(
            (100.0 * number, 0.0), (100.0 * number + offset[0], offset[1]), "h", NOW
        )
        record = record.after_run(sample, SETTINGS)
    return record if runs is None else CellCorrections(runs, record.samples)


def test_without_samples_the_prior_is_perceptions() -> None:
    estimate = CellCorrections().estimate(SETTINGS, 2.4, NOW)
    assert estimate.shift_mm == (0.0, 0.0)
    assert estimate.prior_sigma_mm == 2.4
    assert estimate.samples == 0


def test_one_sample_shifts_and_sharpens_the_prior() -> None:
    estimate = cell_with([(-2.0, 1.0)]).estimate(SETTINGS, 2.4, NOW)
    systematic = 2.4**2 - 0.6**2
    gain = systematic / (0.36 + systematic)
    assert estimate.shift_mm == pytest.approx((-2.0 * gain, 1.0 * gain))
    assert 0.6 < estimate.prior_sigma_mm < 0.9


def test_two_verified_insertions_shrink_the_error_at_a_third_hole() -> None:
    """A cell with a systematic error (hand-eye, the arm) of (-1.8, 0.9) mm and a residual
    of 0.3 mm per hole: after two verified insertions the third hole's corrected estimate
    is far closer than perception's."""
    rng = np.random.default_rng(3)
    systematic = np.array([-1.8, 0.9])
    errors = [systematic + rng.normal(0.0, 0.3, 2) for _ in range(3)]
    record = cell_with([tuple(e) for e in errors[:2]])
    estimate = record.estimate(SETTINGS, 2.4, NOW)
    corrected = errors[2] - np.array(estimate.shift_mm)
    assert np.linalg.norm(corrected) < 0.4 * np.linalg.norm(errors[2])
    assert estimate.prior_sigma_mm < 1.0


def test_scattered_samples_widen_the_residual() -> None:
    tight = cell_with([(-2.0, 1.0), (-2.1, 1.1), (-1.9, 0.9)]).estimate(SETTINGS, 2.4, NOW)
    loose = cell_with([(-4.0, 3.0), (0.5, -1.0), (-2.0, 1.0)]).estimate(SETTINGS, 2.4, NOW)
    assert loose.prior_sigma_mm > tight.prior_sigma_mm


def test_old_samples_age_out() -> None:
    fresh = cell_with([(-2.0, 1.0)]).estimate(SETTINGS, 2.4, NOW)
    aged = cell_with([(-2.0, 1.0)], runs=200).estimate(SETTINGS, 2.4, NOW)
    assert aged.weight < 1e-2 * fresh.weight
    assert abs(aged.shift_mm[0]) < abs(fresh.shift_mm[0])
    expired = cell_with([(-2.0, 1.0)]).estimate(SETTINGS, 2.4, NOW + timedelta(days=31))
    assert expired.samples == 0


def test_the_file_keeps_its_samples_and_at_most_max_samples(tmp_path: Path) -> None:
    path = tmp_path / "cell" / "corrections.json"
    settings = CorrectionsConfig(max_samples=2)
    record = CellCorrections.load(path)
    for offset in (1.0, 2.0, 3.0):
        record = record.after_run(record.sample((0.0, 0.0), (offset, 0.0), "h", NOW), settings)
    record.save(path)
    loaded = CellCorrections.load(path)
    assert loaded == record
    assert loaded.runs == 3
    assert [s.offset_mm[0] for s in loaded.samples] == [2.0, 3.0]
    assert not list(path.parent.glob(".*"))


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("not json", "not a readable corrections file"),
        ('{"version": 7}', "version 1"),
        ('{"version": 1, "samples": [{"run": 0}]}', r"samples\[0\]"),
        (
            '{"version": 1, "samples": [{"run": 0, "recorded_at": "yesterday", '
            '"hole_xy_mm": [0, 0], "offset_mm": [0, 0]}]}',
            "ISO 8601",
        ),
        (
            '{"version": 1, "samples": [{"run": 0, "recorded_at": "2026-01-01T00:00:00", '
            '"hole_xy_mm": [0, 0], "offset_mm": [NaN, 0]}]}',
            "must be finite",
        ),
        ('{"version": 1, "runs": -1}', "runs must be a count"),
    ],
)
def test_a_bad_file_is_refused_naming_it(tmp_path: Path, content: str, message: str) -> None:
    path = tmp_path / "corrections.json"
    path.write_text(content)
    with pytest.raises(InputError, match=message) as raised:
        CellCorrections.load(path)
    assert str(path) in str(raised.value)


def test_the_file_says_what_it_is(tmp_path: Path) -> None:
    path = tmp_path / "corrections.json"
    sample = CorrectionSample(0, NOW.isoformat(), (1.0, 2.0), (0.5, -0.5), "candidate 3")
    CellCorrections(1, (sample,)).save(path)
    data = json.loads(path.read_text())
    assert data["version"] == 1
    assert "delete the file to reset" in data["about"]
    assert data["samples"][0]["hole"] == "candidate 3"
    assert math.isclose(data["samples"][0]["offset_mm"][0], 0.5)
