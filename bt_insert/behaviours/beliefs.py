"""The hole beliefs of an episode: perception's estimates updated by every attempt's evidence.

:class:`HoleBeliefs` is a context service like the attempt log: the belief of a hole is a
function of its prior (perception's position, moved by the cell's corrections) and the
records of the attempts at it, so it is recomputed from the blackboard when asked and
never stored apart from them. Approach aims at its mean and records it in the attempt;
the attempt log asks for the belief after the evidence when an attempt closes; Spiral
sizes its search from it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, replace
from typing import Any

from bt_insert import blackboard
from bt_insert.belief import BeliefEstimate, HoleBelief, Point
from bt_insert.config import BeliefConfig, Config
from bt_insert.corrections import CellCorrections, CorrectionEstimate, utc_now
from bt_insert.records import AttemptRecord


def peg_position(record: AttemptRecord, tool_xy: Point) -> Point:
    """Where the peg tip was when the tool stood at ``tool_xy`` during the attempt.

    The approach moved the tool by the in-hand correction so that the peg, not the tool,
    was over the believed hole: the same offset applies to every tool position of the
    attempt (the yaw does not change within it).

    Args:
        record: The attempt.
        tool_xy: A tool position of the attempt, world mm.

    Returns:
        The peg tip's world xy.
    """
    if record.tool_xyz is None:
        return tool_xy
    dx = record.target_xyz[0] - record.tool_xyz[0]
    dy = record.target_xyz[1] - record.tool_xyz[1]
    return tool_xy[0] + dx, tool_xy[1] + dy


def with_evidence(
    belief: HoleBelief, record: AttemptRecord, config: BeliefConfig, edge_reach_mm: float
) -> HoleBelief:
    """The belief after what one ended attempt felt.

    Args:
        belief: The belief before the attempt.
        record: The attempt at the same hole.
        config: ``insertion.belief``.
        edge_reach_mm: From an opening's edge to its centre plus half the peg, mm.

    Returns:
        The updated belief.
    """
    if record.seated_xy_mm is not None:
        # Verified in its mate: the peg's position is the hole's, to within the fit.
        return belief.entered(record.seated_xy_mm, config.capture_mm, 1.0, 1.0)
    if record.entry_xy_mm is not None:
        # An entry says far more than the search that led to it.
        point = peg_position(record, record.entry_xy_mm)
        reach = (record.spiral_radius_mm or 0.0) + config.capture_mm
        return belief.entered(point, config.capture_mm, config.entry_confidence, math.pi * reach**2)
    if record.spiral_centre_xy_mm is not None:
        centre = peg_position(record, record.spiral_centre_xy_mm)
        belief = belief.searched(
            centre, record.spiral_radius_mm or 0.0, config.capture_mm, config.detection_probability
        )
    for pause in record.pause_xy_mm:
        belief = belief.brushed(peg_position(record, pause), edge_reach_mm, config.pause_weight)
    return belief


class HoleBeliefs:
    """Computes each hole's belief from its prior and the attempts at it.

    Args:
        config: ``insertion.belief``.
        corrections: The cell's corrections from earlier verified insertions: they move
            perception's estimate of every hole and sharpen its prior; None: none.
    """

    def __init__(self, config: BeliefConfig, corrections: CorrectionEstimate | None = None) -> None:
        self.config = config
        self.corrections = corrections
        self.prior_shift_mm = (0.0, 0.0) if corrections is None else corrections.shift_mm
        self._board = blackboard.client("HoleBeliefs", "Hole Beliefs", read=("candidates",))

    @property
    def prior_sigma_mm(self) -> float:
        """1-sigma per axis of the prior: the corrections', else ``config.prior_sigma_mm``."""
        if self.corrections is None:
            return self.config.prior_sigma_mm
        return self.corrections.prior_sigma_mm

    def perceived_xy(self, hole_index: int) -> Point:
        """Perception's estimate of a hole, uncorrected, world mm."""
        x, y = (float(v) for v in self._board.candidates[hole_index].centroid_world[:2])
        return x, y

    def prior(self, hole_index: int) -> HoleBelief:
        """Perception's estimate of a hole, moved by the corrections.

        Args:
            hole_index: Index of the candidate.

        Returns:
            The prior belief.
        """
        x, y = self.perceived_xy(hole_index)
        mean = (x + self.prior_shift_mm[0], y + self.prior_shift_mm[1])
        return HoleBelief.gaussian(mean, self.prior_sigma_mm, self.config.resolution_mm)

    def belief(self, hole_index: int, records: Sequence[AttemptRecord]) -> HoleBelief:
        """The hole's belief after every ended attempt at it in ``records``.

        Args:
            hole_index: Index of the candidate.
            records: Attempts, in order; only ended ones at this hole count.

        Returns:
            The belief (the prior when re-localisation is off).
        """
        belief = self.prior(hole_index)
        if not self.config.enabled:
            return belief
        reach = 0.5 * max(float(v) for v in self._board.candidates[hole_index].extent_mm)
        for record in records:
            if record.hole_index == hole_index and record.outcome != "running":
                belief = with_evidence(belief, record, self.config, max(reach, 0.5))
        return belief

    def estimate(self, hole_index: int, records: Sequence[AttemptRecord]) -> BeliefEstimate:
        """Mean and covariance of :meth:`belief`."""
        return self.belief(hole_index, records).estimate()

    def annotate(self, closed: AttemptRecord, records: Sequence[AttemptRecord]) -> AttemptRecord:
        """The closed attempt with its ``belief_after``.

        Args:
            closed: The attempt just closed.
            records: Every attempt, ``closed`` last.

        Returns:
            A copy of ``closed`` with the belief after its evidence (unchanged when the
            hole is not among the candidates: a step ticked on its own).
        """
        if not self._board.exists("candidates") or closed.hole_index >= len(self._board.candidates):
            return closed
        return replace(closed, belief_after=self.estimate(closed.hole_index, records))


def demotion(hole_index: int, records: Sequence[AttemptRecord]) -> str | None:
    """Why the evidence says a hole is not the peg's mate, if it does.

    A plug that went past its seated depth, or sits looser than its mate allows, entered
    an opening larger than its mate: that opening is the hole aimed at (or one beside
    it), and no other yaw makes it the mate.

    Args:
        hole_index: Index of the candidate.
        records: Attempts so far.

    Returns:
        The reason, or None.
    """
    for number, record in enumerate(records, start=1):
        if record.hole_index == hole_index and record.wrong_opening is not None:
            return f"attempt {number}: {record.wrong_opening}"
    return None


def corrected_beliefs(config: Config) -> HoleBeliefs:
    """The episode's hole beliefs, with the cell's corrections when it keeps a file of them.

    Args:
        config: Full configuration (``cell.corrections``, ``insertion.belief``).

    Returns:
        The beliefs.

    Raises:
        InputError: If the corrections file is not one (names the file).
    """
    settings = config.cell.corrections
    belief = config.insertion.belief
    if settings.file is None:
        return HoleBeliefs(belief)
    record = CellCorrections.load(settings.file)
    return HoleBeliefs(belief, record.estimate(settings, belief.prior_sigma_mm, utc_now()))


def record_correction(
    config: Config, beliefs: HoleBeliefs, attempts: Sequence[AttemptRecord], inserted: bool
) -> dict[str, Any]:
    """Adds the run to the cell's corrections file, with its verified insertion if any.

    Args:
        config: Full configuration (``cell.corrections.file`` is set).
        beliefs: The episode's beliefs (perception's estimates, the correction used).
        attempts: The episode's attempts.
        inserted: Whether the episode ended inserted.

    Returns:
        What ``summary.json`` reports under ``corrections``.

    Raises:
        InputError: If the file cannot be read.
        OSError: If it cannot be written.
    """
    settings = config.cell.corrections
    path = settings.file
    if path is None:
        raise ValueError("record_correction() without cell.corrections.file")
    record = CellCorrections.load(path)
    seated = next((a for a in attempts if a.outcome == "inserted" and a.seated_xy_mm), None)
    sample = None
    if inserted and seated is not None and seated.seated_xy_mm is not None:
        sample = record.sample(
            beliefs.perceived_xy(seated.hole_index),
            seated.seated_xy_mm,
            f"candidate {seated.hole_index}",
            utc_now(),
        )
    record.after_run(sample, settings).save(path)
    return {
        "file": str(path),
        "used": None if beliefs.corrections is None else beliefs.corrections.to_dict(),
        "recorded": None if sample is None else asdict(sample),
    }
