"""Where to touch the plate beside a hole, to measure its height with the peg.

Perception's plate height carries the depth camera's scale error and the hand-eye
calibration's (several mm at the overview distance). Every depth the executive judges is
measured from the plate (:mod:`bt_insert.motion.depth`), so before the attempts at a hole
the peg touches the plate beside it: at a point off the hole's edge, across or along its
long axis, as clear of every detected hole as it is of this one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from bt_insert.perception.localisation import HoleCandidate


def _half_diagonal(candidate: HoleCandidate) -> float:
    along, across = candidate.extent_mm
    return 0.5 * math.hypot(along, across)


def touch_point(
    candidates: Sequence[HoleCandidate], index: int, offset_mm: float
) -> tuple[float, float] | None:
    """A point of the plate beside a hole, clear of every detected hole.

    The four points ``offset_mm`` beyond the hole's edge, across and along its long axis,
    are tried; each must keep ``offset_mm`` from every other candidate's bounding circle.
    The clearest one is chosen (across first on a tie: a row of holes leaves room there).

    Args:
        candidates: The detected holes.
        index: The hole's index among them.
        offset_mm: Distance from the hole's edge, and the least clearance from the others.

    Returns:
        The world xy, or None when every side is crowded.

    Raises:
        ValueError: If ``index`` is out of range or ``offset_mm`` is not positive.
    """
    if not 0 <= index < len(candidates):
        raise ValueError(f"no hole candidate {index} among {len(candidates)}")
    if not (math.isfinite(offset_mm) and offset_mm > 0.0):
        raise ValueError(f"offset_mm must be > 0, got {offset_mm}")
    hole = candidates[index]
    centre = np.asarray(hole.centroid_world, dtype=float)[:2]
    yaw = float(hole.long_axis_world_yaw)
    along_axis = np.array([math.cos(yaw), math.sin(yaw)])
    across_axis = np.array([-along_axis[1], along_axis[0]])
    along, across = hole.extent_mm
    sides = (
        (across_axis, 0.5 * across),
        (-across_axis, 0.5 * across),
        (along_axis, 0.5 * along),
        (-along_axis, 0.5 * along),
    )
    others = [c for k, c in enumerate(candidates) if k != index]
    best: tuple[float, float] | None = None
    best_clearance = -math.inf
    for direction, half in sides:
        point = centre + direction * (half + offset_mm)
        clearance = min(
            (
                float(np.linalg.norm(point - np.asarray(o.centroid_world, dtype=float)[:2]))
                - _half_diagonal(o)
                for o in others
            ),
            default=math.inf,
        )
        if clearance >= offset_mm and clearance > best_clearance:
            best, best_clearance = (float(point[0]), float(point[1])), clearance
    return best


def plate_height_from_neighbour(
    candidates: Sequence[HoleCandidate],
    heights: dict[int, float],
    index: int,
    within_mm: float,
) -> tuple[int, float] | None:
    """The plate height at a hole, carried over from a touch beside a nearby hole.

    A touch measures the plate's height at one point; perception's plane normal around the
    two holes gives its slope between them, which the depth camera measures well even when
    its absolute height is millimetres off (a scale error moves the whole plate).

    Args:
        candidates: The detected holes.
        heights: Touched plate heights by candidate index.
        index: The hole whose plate height is wanted.
        within_mm: Farthest neighbour to carry a height from.

    Returns:
        The neighbour's index and the height at ``index``, or None without a touched
        neighbour within reach.
    """
    here = candidates[index]
    best: tuple[float, int] | None = None
    for other, _height in heights.items():
        if other == index or not 0 <= other < len(candidates):
            continue
        distance = float(
            np.linalg.norm(
                np.subtract(candidates[other].centroid_world[:2], here.centroid_world[:2])
            )
        )
        if distance <= within_mm and (best is None or distance < best[0]):
            best = (distance, other)
    if best is None:
        return None
    neighbour = candidates[best[1]]
    normal = np.add(here.normal_world, neighbour.normal_world)
    if not (np.all(np.isfinite(normal)) and normal[2] > 0.0):
        return None
    dx, dy = np.subtract(here.centroid_world[:2], neighbour.centroid_world[:2])
    rise = -(normal[0] * dx + normal[1] * dy) / normal[2]
    return best[1], float(heights[best[1]] + rise)
