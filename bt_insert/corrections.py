"""The cell's corrections: where verified insertions showed the holes really were.

A verified insertion is a measurement: the peg is in the hole, so the tool's position
(moved by the in-hand correction) is where the hole is, and its offset from perception's
estimate is the localisation error at that hole. Much of that error is the cell's own and
the same for every hole near it: the hand-eye calibration, the arm's absolute error over
a small region, the depth camera's scale. :class:`CellCorrections` keeps these offsets in
a JSON file the user can read, edit or delete (``cell.corrections.file``), and
:meth:`CellCorrections.estimate` turns them into the shift and the sharper prior that the
next holes start from.

The estimate treats each offset as the systematic error ``s`` plus a residual that is
the hole's own (``residual_sigma_mm``): with ``W`` samples' worth of weight, the shift is
the weighted mean shrunk towards zero by ``W sigma_s^2 / (sigma_r^2 + W sigma_s^2)`` and
the prior's variance is ``sigma_r^2`` plus what is left of ``sigma_s^2``. From three
samples on, their own scatter about the mean may widen ``sigma_r``. Samples lose
half their weight every ``half_life_runs`` runs and are dropped after ``max_age_days``:
the cell drifts (a re-mounted camera, a warm arm), and old evidence must give way.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import asdict, dataclass, replace
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from bt_insert.config import CorrectionsConfig
from bt_insert.errors import InputError

FORMAT_VERSION = 1
"""Version of the corrections file's layout."""


@dataclass(frozen=True)
class CorrectionSample:
    """One verified insertion's localisation error.

    Attributes:
        run: The run counter of the file when it was recorded.
        recorded_at: UTC time, ISO 8601.
        hole_xy_mm: Perception's estimate of the hole, world mm.
        offset_mm: Where the peg went in minus that estimate, world mm.
        hole: Which hole it was (a name or the candidate index), for the reader.
    """

    run: int
    recorded_at: str
    hole_xy_mm: tuple[float, float]
    offset_mm: tuple[float, float]
    hole: str = ""


@dataclass(frozen=True)
class CorrectionEstimate:
    """What the corrections say about the next hole.

    Attributes:
        shift_mm: Add to perception's estimate of a hole.
        prior_sigma_mm: 1-sigma per axis of the corrected estimate.
        samples: Samples that contributed.
        weight: Their total weight (aged).
    """

    shift_mm: tuple[float, float]
    prior_sigma_mm: float
    samples: int
    weight: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly values."""
        return {
            "shift_mm": [round(v, 4) for v in self.shift_mm],
            "prior_sigma_mm": round(self.prior_sigma_mm, 4),
            "samples": self.samples,
            "weight": round(self.weight, 4),
        }


def _parse_time(text: str, where: str) -> datetime:
    try:
        value = datetime.fromisoformat(text)
    except ValueError as error:
        raise InputError(f"{where}: recorded_at {text!r} is not an ISO 8601 time") from error
    return value if value.tzinfo is not None else value.replace(tzinfo=UTC)


def _pair(value: Any, where: str) -> tuple[float, float]:
    if not (isinstance(value, list | tuple) and len(value) == 2):
        raise InputError(f"{where}: expected [x, y], got {value!r}")
    x, y = (float(v) for v in value)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError(f"{where}: [x, y] must be finite, got {value!r}")
    return x, y


@dataclass(frozen=True)
class CellCorrections:
    """The corrections file's content.

    Attributes:
        runs: Runs that used the file so far (samples age by it).
        samples: Verified insertions, oldest first.
    """

    runs: int = 0
    samples: tuple[CorrectionSample, ...] = ()

    @classmethod
    def load(cls, path: Path) -> CellCorrections:
        """Reads a corrections file; a missing file is an empty record.

        Args:
            path: The file.

        Returns:
            The corrections.

        Raises:
            InputError: If the file is not a corrections file (names the file and the
                entry).
        """
        if not path.exists():
            return cls()
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as error:
            raise InputError(f"{path}: not a readable corrections file: {error}") from error
        if not isinstance(data, dict) or data.get("version") != FORMAT_VERSION:
            raise InputError(f"{path}: not a corrections file of version {FORMAT_VERSION}")
        samples = []
        for number, entry in enumerate(data.get("samples", [])):
            where = f"{path}: samples[{number}]"
            if not isinstance(entry, dict):
                raise InputError(f"{where}: expected an object")
            try:
                samples.append(
                    CorrectionSample(
                        run=int(entry["run"]),
                        recorded_at=_parse_time(str(entry["recorded_at"]), where).isoformat(),
                        hole_xy_mm=_pair(entry["hole_xy_mm"], f"{where}.hole_xy_mm"),
                        offset_mm=_pair(entry["offset_mm"], f"{where}.offset_mm"),
                        hole=str(entry.get("hole", "")),
                    )
                )
            except (KeyError, TypeError, ValueError) as error:
                raise InputError(f"{where}: {type(error).__name__}: {error}") from error
        runs = data.get("runs", 0)
        if not isinstance(runs, int) or runs < 0:
            raise InputError(f"{path}: runs must be a count, got {runs!r}")
        return cls(runs, tuple(samples))

    def save(self, path: Path) -> None:
        """Writes the file atomically (a crash leaves the old one).

        Args:
            path: The file.
        """
        data = {
            "version": FORMAT_VERSION,
            "about": "bt_insert cell corrections: offsets of verified insertions from "
            "perception's hole estimates; delete the file to reset",
            "runs": self.runs,
            "samples": [asdict(sample) for sample in self.samples],
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        try:
            with os.fdopen(handle, "w") as stream:
                json.dump(data, stream, indent=2)
                stream.write("\n")
            os.replace(temporary, path)
        except BaseException:
            Path(temporary).unlink(missing_ok=True)
            raise

    def after_run(
        self, sample: CorrectionSample | None, config: CorrectionsConfig
    ) -> CellCorrections:
        """The record after one more run, with its sample if it verified an insertion.

        Args:
            sample: The run's verified insertion, if any.
            config: ``cell.corrections`` (``max_samples``).

        Returns:
            The new record.
        """
        samples = self.samples if sample is None else (*self.samples, sample)
        return replace(self, runs=self.runs + 1, samples=samples[-config.max_samples :])

    def sample(
        self,
        hole_xy_mm: tuple[float, float],
        seated_xy_mm: tuple[float, float],
        hole: str,
        now: datetime,
    ) -> CorrectionSample:
        """A sample of this run from a verified insertion.

        Args:
            hole_xy_mm: Perception's estimate of the hole.
            seated_xy_mm: Where the peg was verified, world mm.
            hole: Which hole.
            now: The time.

        Returns:
            The sample.
        """
        offset = (seated_xy_mm[0] - hole_xy_mm[0], seated_xy_mm[1] - hole_xy_mm[1])
        return CorrectionSample(self.runs, now.isoformat(), hole_xy_mm, offset, hole)

    def estimate(
        self, config: CorrectionsConfig, prior_sigma_mm: float, now: datetime
    ) -> CorrectionEstimate:
        """The shift and prior sigma the samples give for the next hole.

        Args:
            config: ``cell.corrections``.
            prior_sigma_mm: Perception's error without corrections
                (``insertion.belief.prior_sigma_mm``).
            now: The time (samples older than ``max_age_days`` are left out).

        Returns:
            The estimate; no shift and ``prior_sigma_mm`` without samples.
        """
        residual = min(config.residual_sigma_mm, prior_sigma_mm)
        systematic_var = prior_sigma_mm**2 - residual**2
        oldest = now - timedelta(days=config.max_age_days)
        weight = sx = sy = 0.0
        used = 0
        kept = []
        for sample in self.samples:
            if _parse_time(sample.recorded_at, "corrections") < oldest:
                continue
            kept.append(sample)
            age = max(self.runs - sample.run - 1, 0)
            w = 0.5 ** (age / config.half_life_runs)
            weight += w
            sx += w * sample.offset_mm[0]
            sy += w * sample.offset_mm[1]
            used += 1
        if used == 0 or systematic_var <= 0.0:
            return CorrectionEstimate((0.0, 0.0), prior_sigma_mm, 0, 0.0)
        mean = (sx / weight, sy / weight)
        if used >= 3:
            # The samples' own scatter about their mean: a cell whose holes differ more
            # than residual_sigma_mm says so, and the prior widens to match.
            scatter = sum(
                0.5 ** (max(self.runs - sample.run - 1, 0) / config.half_life_runs)
                * ((sample.offset_mm[0] - mean[0]) ** 2 + (sample.offset_mm[1] - mean[1]) ** 2)
                for sample in kept
            )
            measured = math.sqrt(scatter / (2.0 * weight) * used / (used - 1))
            residual = min(max(residual, measured), prior_sigma_mm)
            systematic_var = max(prior_sigma_mm**2 - residual**2, 0.0)
            if systematic_var <= 0.0:
                return CorrectionEstimate((0.0, 0.0), prior_sigma_mm, used, weight)
        gain = weight * systematic_var / (residual**2 + weight * systematic_var)
        left = systematic_var * residual**2 / (residual**2 + weight * systematic_var)
        shift = (gain * mean[0], gain * mean[1])
        return CorrectionEstimate(shift, math.sqrt(residual**2 + left), used, weight)


def utc_now() -> datetime:
    """The current UTC time (one place to read the clock for the corrections)."""
    return datetime.now(UTC)
