"""How deep the peg is, as the cell observes it: the one definition of *entered* and *seated*.

Depth is the drop of the tool below the attempt's reference height, a position the robot
measures, never the simulator's truth nor perception's belief. The reference is the plate
at the hole's rim, touched by the attempt itself at its own yaw
(:func:`depth_reference`); the touch beside the hole is its prior and the fallback when
the peg met no rim. A drop read under another pressing force than the reference's is
corrected for the wrist's axial compression (:func:`uncompressed_drop`). The spiral stops once the
peg has *entered* (dropped by ``insertion.insertion_depth_mm``); the seating push and the
verification ask for *seated*: within ``insertion.seat.depth_tolerance_mm`` of the plug's
insertion depth, on either side. A plug in its mate stops at that depth (its shell meets
the receptacle); one that goes deeper is in an opening that is not its mate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from bt_insert.config import InsertionConfig, SeatConfig

ReferenceSource = Literal["rim", "earlier rim", "beside", "contact"]
"""Where an attempt's depth reference came from: the plate at the hole's rim felt by this
attempt, by an earlier attempt at the same hole, the plate touched beside the hole, or
(no touch beside) wherever contact was made."""


def drop_below_contact(contact_height_mm: float, tool_z_mm: float) -> float:
    """How far the tool is below the contact height.

    Args:
        contact_height_mm: World z of the tool at contact.
        tool_z_mm: Measured world z of the tool.

    Returns:
        The drop in mm (negative above the contact height); NaN when an input is not finite.
    """
    if not (math.isfinite(contact_height_mm) and math.isfinite(tool_z_mm)):
        return math.nan
    return contact_height_mm - tool_z_mm


def uncompressed_drop(
    drop_mm: float, force_n: float, reference_force_n: float, stiffness_n_per_mm: float
) -> float:
    """The drop with the wrist's axial compression taken out.

    The tool reads lower the harder the peg presses: by ``F / k`` below where the tip
    rests. A drop read under ``force_n`` against a reference read under
    ``reference_force_n`` is therefore ``(force_n - reference_force_n) / k`` deeper than
    the tip went.

    Args:
        drop_mm: Drop below the reference, as the tool reads it.
        force_n: Pressing force when the drop was read.
        reference_force_n: Pressing force when the reference was read.
        stiffness_n_per_mm: Axial stiffness between the tool flange and the peg tip.

    Returns:
        The tip's drop in mm (NaN stays NaN).
    """
    return drop_mm - (force_n - reference_force_n) / stiffness_n_per_mm


@dataclass(frozen=True)
class DepthReference:
    """The height an attempt's depths are measured from.

    Attributes:
        height_mm: World z of the tool on the plate around the hole under
            ``insertion.contact_force_n``.
        source: Where it came from (:data:`ReferenceSource`).
    """

    height_mm: float
    source: ReferenceSource


def depth_reference(
    rim_mm: float | None,
    earlier_rim_mm: float | None,
    beside_mm: float | None,
    contact_mm: float,
    band_mm: float,
) -> DepthReference:
    """Chooses the attempt's depth reference: the rim it felt, judged against the touch beside.

    The touch beside the hole is a prior: it was made at another pose (another yaw,
    ``insertion.touch.offset_mm`` away), so the arm's pose-dependent error and the
    plate's tilt separate it from the rim by a fraction of a millimetre. A rim reading
    farther than ``band_mm`` from it is not the plate around the hole (a lead-in deep
    under the peg, clutter) and the prior stands.

    Args:
        rim_mm: The rim height this attempt felt: the spiral's median sliding height, else
            where the descent settled on the plate; None when it entered without either.
        earlier_rim_mm: The rim height an earlier attempt felt at the same hole, if any.
        beside_mm: The plate height touched beside the hole, if it was.
        contact_mm: Where this attempt's descent ended (contact or entry).
        band_mm: ``insertion.touch.reference_band_mm``.

    Returns:
        The reference.
    """
    if beside_mm is None:
        if rim_mm is not None:
            return DepthReference(rim_mm, "rim")
        if earlier_rim_mm is not None:
            return DepthReference(earlier_rim_mm, "earlier rim")
        return DepthReference(contact_mm, "contact")
    if rim_mm is not None and abs(rim_mm - beside_mm) <= band_mm:
        return DepthReference(rim_mm, "rim")
    if earlier_rim_mm is not None and abs(earlier_rim_mm - beside_mm) <= band_mm:
        return DepthReference(earlier_rim_mm, "earlier rim")
    return DepthReference(beside_mm, "beside")


def has_entered(drop_mm: float, insertion: InsertionConfig) -> bool:
    """Whether the peg has dropped into an opening (the spiral's success).

    Args:
        drop_mm: Drop below the contact height.
        insertion: The insertion section.

    Returns:
        True from ``insertion_depth_mm`` down.
    """
    return bool(drop_mm >= insertion.insertion_depth_mm)


def is_seated(drop_mm: float, expected_mm: float, seat: SeatConfig) -> bool:
    """Whether the peg is at its insertion depth.

    Args:
        drop_mm: Drop below the reference height.
        expected_mm: The plug's insertion depth.
        seat: The seat section (``depth_tolerance_mm``).

    Returns:
        True within ``depth_tolerance_mm`` of ``expected_mm`` (False for NaN).
    """
    return bool(abs(drop_mm - expected_mm) <= seat.depth_tolerance_mm)


def is_past_depth(drop_mm: float, expected_mm: float, seat: SeatConfig) -> bool:
    """Whether the peg went deeper than its mate would let it: a wrong opening.

    Args:
        drop_mm: Drop below the reference height.
        expected_mm: The plug's insertion depth.
        seat: The seat section (``depth_tolerance_mm``).

    Returns:
        True beyond ``expected_mm + depth_tolerance_mm``.
    """
    return bool(drop_mm > expected_mm + seat.depth_tolerance_mm)


def is_short(drop_mm: float, expected_mm: float, seat: SeatConfig) -> bool:
    """Whether the peg stopped short of its insertion depth: what a re-seat may free.

    Args:
        drop_mm: Drop below the reference height.
        expected_mm: The plug's insertion depth.
        seat: The seat section (``depth_tolerance_mm``).

    Returns:
        True above ``expected_mm - depth_tolerance_mm`` (False for NaN).
    """
    return bool(drop_mm < expected_mm - seat.depth_tolerance_mm)
