"""Matching behaviours: rank the holes, then rank the yaw hypotheses of one hole."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray
from py_trees.common import Status

from bt_insert import blackboard
from bt_insert.behaviours.base import ContextBehaviour, WorkerBehaviour
from bt_insert.errors import InputError
from bt_insert.perception.view_capture import canonical_hole_view
from bt_insert.perception.yaw import four_rotations, image_angle_to_world_yaw, min_area_rect_theta
from bt_insert.records import YawHypothesis
from bt_insert.scoring.answer import Answer
from bt_insert.scoring.ranking import rank
from bt_insert.views import ViewPair

ROTATIONS_DEG = (0, 90, 180, 270)
FINE_ROTATIONS_DEG = tuple(range(0, 360, 30))
"""Rotations of the ``fine`` yaw candidates: twelve, 30 degrees apart."""
DUPLICATE_YAW_DEG = 15.0
"""A refined hypothesis this close to a better-ranked one is the same yaw and is dropped:
two rotations refined to within half a step of each other found the same fit."""
GRID_SNAP_DEG = 4.0
"""A refined yaw this close to the rectangle's grid is taken on it: the rectangle's angle
(edge fits on the whole outline) is more precise than the scorer's residual."""


class RankHoles(WorkerBehaviour[list[Answer]]):
    """Asks the scorer which hole mates with the peg and ranks the candidates."""

    def __init__(self, name: str = "Rank Holes") -> None:
        super().__init__(name)
        self.board = blackboard.attach(
            self, read=("peg_views", "hole_views"), write=("hole_answers", "hole_ranking")
        )

    def prepare(self) -> Callable[[], list[Answer]]:
        """Scores every candidate against the peg in one call."""
        scorer, peg, holes = self.context.scorer, self.board.peg_views, list(self.board.hole_views)
        if not holes:
            raise InputError("no hole views to rank")
        return lambda: list(scorer.score_holes(peg, holes))

    def on_result(self, result: list[Answer]) -> Status:
        """Stores the answers and the ranking (Yes by descending p, then No by ascending p)."""
        ranking = rank(result)
        self.board.hole_answers = result
        self.board.hole_ranking = ranking
        best = result[ranking[0]]
        self.feedback_message = (
            f"best candidate {ranking[0]}: {'yes' if best.yes else 'no'} p={best.probability:.3f}"
        )
        return Status.SUCCESS


def hypotheses_from_ranking(
    theta_deg: float,
    answers: Sequence[Answer],
    order: Sequence[int],
    to_world_yaw: Callable[[float], float],
    count: int,
    rotations_deg: Sequence[int] = ROTATIONS_DEG,
    refine: bool = False,
) -> list[YawHypothesis]:
    """Turns ranked rotation answers into yaw hypotheses.

    The canonical crop is the hole view turned so its long axis lies along image x; the view
    of rotation ``r`` shows it turned a further ``r`` clockwise (see
    :func:`bt_insert.perception.yaw.four_rotations`). If that view matches the peg held at
    tool yaw 0, the hole's peg-aligned axis is at image angle ``phi = theta + r``.

    With ``refine`` (the ``fine`` candidates), a scorer that measured the further turn the
    peg needs (:attr:`Answer.angle_deg`) moves the hypothesis to ``theta + r + angle``, off
    the rectangle's grid; neighbouring rotations then often refine to the same yaw, so a
    hypothesis within :data:`DUPLICATE_YAW_DEG` of a better-ranked one is dropped and the
    next in the ranking takes its place. A refined yaw within :data:`GRID_SNAP_DEG` of the
    rectangle's grid (``theta + k * 90``) is put on it.

    Args:
        theta_deg: Minimum-area-rectangle angle of the hole, in [0, 90).
        answers: Scorer answer per rotation, in ``rotations_deg`` order.
        order: Rotation indices, best first.
        to_world_yaw: Maps an image angle in degrees to a world tool yaw in radians.
        count: How many hypotheses to keep (N_SE2).
        rotations_deg: The rotation of each answer's view.
        refine: Add each answer's residual angle and drop duplicates.

    Returns:
        Hypotheses, best first.
    """
    hypotheses: list[YawHypothesis] = []
    for index in order:
        if len(hypotheses) == count:
            break
        rotation = rotations_deg[index]
        residual = answers[index].angle_deg if refine else None
        image_angle = (theta_deg + rotation + (residual or 0.0)) % 360.0
        off_grid = (image_angle - theta_deg + 45.0) % 90.0 - 45.0
        if abs(off_grid) < GRID_SNAP_DEG:
            image_angle = (image_angle - off_grid) % 360.0
        if refine and any(
            abs((image_angle - h.image_angle_deg + 180.0) % 360.0 - 180.0) < DUPLICATE_YAW_DEG
            for h in hypotheses
        ):
            continue
        hypotheses.append(
            YawHypothesis(
                rotation_deg=rotation,
                image_angle_deg=image_angle,
                world_yaw=to_world_yaw(image_angle),
                yes=answers[index].yes,
                probability=answers[index].probability,
            )
        )
    return hypotheses


class EstimateYaw(WorkerBehaviour[list[YawHypothesis]]):
    """Ranks the rotations of the canonical crop of the hole of a given rank.

    ``scoring.yaw_candidates`` chooses them: ``rect4``, the paper's four rotations of the
    minimum-area rectangle, or ``fine``, twelve rotations 30 degrees apart refined by the
    scorer's residual angle (see :func:`hypotheses_from_ranking`).

    Args:
        hole_rank: Rank of the hole in the hole ranking (0 = best).
        name: Behaviour name.
    """

    def __init__(self, hole_rank: int, name: str | None = None) -> None:
        super().__init__(name or f"Estimate Yaw {hole_rank + 1}")
        self.hole_rank = hole_rank
        self.board = blackboard.attach(
            self,
            read=("hole_ranking", "hole_views", "peg_views", "candidates"),
            write=("yaw_hypotheses",),
        )

    def prepare(self) -> Callable[[], list[YawHypothesis]]:
        """Builds the rotations and the world-yaw mapping of this hole's cross view."""
        ranking = self.board.hole_ranking
        if self.hole_rank >= len(ranking):
            raise InputError(
                f"no hole of rank {self.hole_rank + 1}: only {len(ranking)} candidates"
            )
        index = ranking[self.hole_rank]
        views: ViewPair = self.board.hole_views[index]
        candidate = self.board.candidates[index]
        peg, scorer = self.board.peg_views, self.context.scorer
        count = self.context.config.insertion.n_se2
        fine = self.context.config.scoring.yaw_candidates == "fine"
        rotations_deg = FINE_ROTATIONS_DEG if fine else ROTATIONS_DEG

        cross = views.cross
        mask, pose, intrinsics = cross.mask, cross.T_world_camera, cross.intrinsics
        if mask is None or pose is None or intrinsics is None:
            raise InputError("the cross view lacks a mask or camera pose for yaw estimation")
        plane_z = float(candidate.centroid_world[2])

        def job() -> list[YawHypothesis]:
            theta = min_area_rect_theta(mask)
            if fine:
                # Each turn cut from the source crop: turning the canonical crop again
                # would bring its empty corners into view.
                turned = [canonical_hole_view(cross, theta + r) for r in rotations_deg]
            else:
                turned = four_rotations(canonical_hole_view(cross, theta))
            rotations = [ViewPair(view, views.angled) for view in turned]
            answers = list(scorer.score_rotations(peg, rotations))
            center = _mask_centre(mask)

            def to_world(angle_deg: float) -> float:
                return image_angle_to_world_yaw(angle_deg, pose, center, intrinsics, plane_z)

            return hypotheses_from_ranking(
                theta, answers, rank(answers), to_world, count, rotations_deg, refine=fine
            )

        return job

    def on_result(self, result: list[YawHypothesis]) -> Status:
        """Stores the hypotheses of this hole rank."""
        table = dict(self.board.yaw_hypotheses) if self.board.exists("yaw_hypotheses") else {}
        table[self.hole_rank] = result
        self.board.yaw_hypotheses = table
        self.feedback_message = ", ".join(
            f"{math.degrees(h.world_yaw):.1f} deg ({'yes' if h.yes else 'no'} {h.probability:.2f})"
            for h in result
        )
        return Status.SUCCESS


def _mask_centre(mask: NDArray[np.bool_]) -> tuple[float, float]:
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        raise InputError("empty hole mask in the cross view")
    return float(cols.mean()), float(rows.mean())


class NoHoleOfRank(ContextBehaviour):
    """A condition: SUCCESS when the hole ranking has no hole of a rank, FAILURE when it has.

    Put before a behaviour for that rank in a selector, it skips the rank when fewer
    holes were found (the dry-run tree estimates yaws for up to N_ID holes).

    Args:
        hole_rank: Rank of the hole (0 = best).
        name: Behaviour name.
    """

    def __init__(self, hole_rank: int, name: str | None = None) -> None:
        super().__init__(name or f"No Hole {hole_rank + 1}")
        self.hole_rank = hole_rank
        self.board = blackboard.attach(self, read=("hole_ranking",))

    def update(self) -> Status:
        """Compares the rank with the length of the ranking."""
        count = len(self.board.hole_ranking)
        if self.hole_rank < count:
            self.feedback_message = f"hole {self.hole_rank + 1} of {count} ranked"
            return Status.FAILURE
        self.feedback_message = f"only {count} holes ranked"
        return Status.SUCCESS
