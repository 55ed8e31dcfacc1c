"""How tightly the peg is held, as the cell observes it: the one definition of *fits*.

A plug in its mate moves laterally only within its *free set*: the positions of its centre
where it still fits the receptacle, the mate's opening shrunk by the plug's outline (their
Minkowski difference). For a round plug in a round mate that is a disc, for a rectangular
plug in a rectangular mate a rectangle of the play along each side. A plug resting at the
same depth in a larger opening, or on a lead-in, travels further or climbs the slope it
rests on; one in an opening of another shape travels further in some direction (a round
plug in the square its diameter fits: the square's corners, a diagonal 1.41 times its play
along the sides).

The lateral probe (:class:`~bt_insert.motion.primitives.Wiggle`) pushes the tool each way
along ``insertion.wiggle.directions`` axes spread over a half turn (:func:`probe_axes_deg`:
the tool's x and y first, which centre the plug, then the diagonals) until the force
against the motion reaches ``insertion.wiggle.force_n``, strong enough to climb a 45 degree
lead-in under the probe's light press. The tool is then past the wall by the wrist's
compliance, so each wall is taken where the force-displacement line, measured between the
onset force and the wall force, crosses zero (:func:`zero_force_position`): where the plug
touched it, whatever the wrist's stiffness. Both walls of an axis are points of the free
set, so no measurement of a plug in its mate exceeds the extent of the mate's free set
along that axis (:func:`width_mm`) but by the measurement's noise, however the plug slid
along an inclined wall. The peg fits when every axis met two walls within that plus
``insertion.wiggle.play_tolerance_mm`` (:func:`travel_limits`, :func:`judge_fit`).

The mate's free set (:func:`mate_free_set`) is configured (``insertion.wiggle.free_set_mm``,
a polygon in the plug's frame, or ``expected_play_mm``, a disc of that diameter), else the
cell's (the simulated cell computes it from its plug and receptacles), else a disc of
:data:`CONSUMER_CONNECTOR_PLAY_MM`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bt_insert.config import WiggleConfig
from bt_insert.geometry import FloatArray

CONSUMER_CONNECTOR_PLAY_MM = 0.3
"""Upper lateral clearance of a consumer connector in its mate (0.1-0.3 mm), the play
expected when neither the configuration nor the cell knows the plug's."""
DISC_SIDES = 72
"""Sides of the polygon that stands for a round free set: its extent along any direction
is within 0.1 % of the disc's diameter."""


def probe_axes_deg(directions: int) -> tuple[float, ...]:
    """The probe's axes in the order it probes them, degrees from the tool's x axis.

    ``directions`` axes spread evenly over a half turn: the tool's x axis first, then the
    one across it (its y axis when there is one), which together centre the plug in its
    free set, then the others in turn.

    Args:
        directions: How many axes (at least 2).

    Returns:
        Angles in [0, 180), degrees.

    Raises:
        ValueError: If fewer than two axes are asked for.
    """
    if directions < 2:
        raise ValueError(f"probe_axes_deg: at least 2 directions, got {directions}")
    angles = [180.0 * k / directions for k in range(directions)]
    across = min(range(1, directions), key=lambda k: abs(angles[k] - 90.0))
    return (angles[0], angles[across], *(a for k, a in enumerate(angles) if k not in (0, across)))


def axis_name(angle_deg: float) -> str:
    """How the feedback names a probe axis: ``x``, ``y`` or its angle from the tool's x.

    Args:
        angle_deg: Angle of the axis from the tool's x axis, degrees.

    Returns:
        The name.
    """
    if math.isclose(angle_deg, 0.0, abs_tol=1e-9):
        return "x"
    if math.isclose(angle_deg, 90.0, abs_tol=1e-9):
        return "y"
    return f"{angle_deg:g} deg"


def disc_free_set(play_mm: float) -> FloatArray:
    """The free set of a plug with the same play in every direction: a disc.

    Args:
        play_mm: Its diameter, the play across, mm.

    Returns:
        ``(DISC_SIDES, 2)`` vertices of the regular polygon inscribed in it, counter-clockwise.
    """
    angles = np.linspace(0.0, 2.0 * math.pi, DISC_SIDES, endpoint=False)
    return 0.5 * play_mm * np.column_stack([np.cos(angles), np.sin(angles)])


def mate_free_set(wiggle: WiggleConfig, cell_free_set: FloatArray | None) -> FloatArray:
    """The free set of the held plug in its mate, as the executive knows it.

    Args:
        wiggle: The probe's settings.
        cell_free_set: The cell's free set of its plug (plug frame, mm), or None.

    Returns:
        Polygon vertices in the plug's frame, mm: ``free_set_mm`` when configured, else a
        disc of ``expected_play_mm``, else the cell's, else a disc of
        :data:`CONSUMER_CONNECTOR_PLAY_MM`.
    """
    if wiggle.free_set_mm is not None:
        return np.asarray(wiggle.free_set_mm, dtype=float)
    if wiggle.expected_play_mm is not None:
        return disc_free_set(wiggle.expected_play_mm)
    if cell_free_set is not None:
        return np.asarray(cell_free_set, dtype=float)
    return disc_free_set(CONSUMER_CONNECTOR_PLAY_MM)


def width_mm(free_set: FloatArray, angle_rad: float) -> float:
    """The extent of a free set along a direction: the most a probe along it reads.

    The two walls of a probe axis are where the plug first touched them, each a point of
    the free set on the axis's line; a plug that slides along an inclined wall into a
    corner of the free set before the force ramp is measured has its wall taken nearer
    that corner. Either way both lie within the free set, so the distance between them
    along the axis is at most the set's extent along it.

    Args:
        free_set: ``(N, 2)`` points whose convex hull is the free set, mm.
        angle_rad: The direction, radians, in the free set's frame.

    Returns:
        The extent, mm (0 for a single point).
    """
    along = np.asarray(free_set, dtype=float) @ np.array([math.cos(angle_rad), math.sin(angle_rad)])
    return float(along.max() - along.min())


def travel_limits(
    free_set: FloatArray, axes_deg: Sequence[float], plug_yaw_rad: float, tolerance_mm: float
) -> tuple[float, ...]:
    """The largest play a mate allows along each probe axis.

    Args:
        free_set: The mate's free set (:func:`mate_free_set`), plug frame, mm.
        axes_deg: The probe's axes, degrees from the tool's x axis.
        plug_yaw_rad: Yaw of the plug's frame from the tool's (its estimated grasp yaw).
        tolerance_mm: Measured play allowed beyond the free set's extent
            (``insertion.wiggle.play_tolerance_mm``).

    Returns:
        Per axis, the free set's extent along it plus the tolerance, mm.
    """
    return tuple(
        width_mm(free_set, math.radians(a) - plug_yaw_rad) + tolerance_mm for a in axes_deg
    )


def zero_force_position(
    onset_position: float, onset_force: float, wall_position: float, wall_force: float
) -> float:
    """Where a wall's force-displacement line crosses zero force, along one direction.

    Args:
        onset_position: Position (along the probe direction, mm) where the force against
            the motion first reached ``onset_force``.
        onset_force: That force, N.
        wall_position: Position where it reached ``wall_force``.
        wall_force: That force, N (larger than ``onset_force``).

    Returns:
        The extrapolated contact position, mm; the onset position when the two forces are
        too close to give a slope, NaN for non-finite input.
    """
    values = (onset_position, onset_force, wall_position, wall_force)
    if not all(math.isfinite(v) for v in values):
        return math.nan
    rise = wall_force - onset_force
    if rise <= 1e-9:
        return onset_position
    # Compliance over the ramp: mm per N, never negative (a wall does not pull).
    compliance = max(0.0, (wall_position - onset_position) / rise)
    return onset_position - compliance * onset_force


@dataclass(frozen=True)
class FitVerdict:
    """What the lateral probe says of the fit.

    Attributes:
        play_mm: Clearance between the walls along each probe axis with the wrist's
            compliance taken out (None for an axis without two walls).
        axes_deg: The probe's axes, degrees from the tool's x axis.
        max_play_mm: The largest play a mate allows along each (:func:`travel_limits`).
        free_direction: The first direction that met no wall within the travel, or None.
        fits: Every axis met walls within its ``max_play_mm``.
        reason: One line for the feedback and the attempt record.
    """

    play_mm: tuple[float | None, ...]
    axes_deg: tuple[float, ...]
    max_play_mm: tuple[float, ...]
    free_direction: str | None
    fits: bool
    reason: str


def judge_fit(
    play_mm: Sequence[float | None],
    axes_deg: Sequence[float],
    free_direction: str | None,
    limits: Sequence[float],
    travel_mm: float,
) -> FitVerdict:
    """Judges the probe's measurement against the largest play a mate allows.

    Args:
        play_mm: Compliance-free play along each probe axis (None where not measured).
        axes_deg: The probe's axes, degrees from the tool's x axis.
        free_direction: The direction that met no wall, or None.
        limits: The largest play a mate allows along each axis (:func:`travel_limits`), mm.
        travel_mm: The probe's longest leg (``insertion.wiggle.travel_mm``).

    Returns:
        The verdict.

    Raises:
        ValueError: If the plays, axes and limits differ in number.
    """
    if not len(play_mm) == len(axes_deg) == len(limits):
        raise ValueError(
            f"judge_fit: {len(play_mm)} plays, {len(axes_deg)} axes, {len(limits)} limits"
        )
    play, axes, allowed = tuple(play_mm), tuple(float(a) for a in axes_deg), tuple(limits)

    def verdict(fits: bool, reason: str, free: str | None = None) -> FitVerdict:
        return FitVerdict(play, axes, allowed, free, fits, reason)

    if free_direction is not None:
        return verdict(
            False, f"no wall within {travel_mm:.2f} mm along tool {free_direction}", free_direction
        )
    names = [axis_name(a) for a in axes]
    missing = [name for name, p in zip(names, play, strict=True) if p is None]
    if missing or not axes:
        return verdict(False, f"play along tool {', '.join(missing) or 'any axis'} not measured")
    measured = [float(p) for p in play if p is not None]
    if not all(math.isfinite(p) for p in measured):
        return verdict(False, "play not finite")
    shown = ", ".join(f"{n} {p:.2f}" for n, p in zip(names, measured, strict=True))
    limits_shown = ", ".join(f"{a:.2f}" for a in allowed)
    over = [(p - a, n, p, a) for n, p, a in zip(names, measured, allowed, strict=True) if p > a]
    if over:
        _, name, p, a = max(over)
        return verdict(
            False,
            f"too loose for a mate along tool {name}: {p:.2f} mm, a mate allows {a:.2f}"
            f" (play {shown} mm)",
        )
    return verdict(True, f"held by walls: play {shown} mm, a mate allows {limits_shown}")
