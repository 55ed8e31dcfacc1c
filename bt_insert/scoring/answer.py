"""The answer of a scorer to one query, and the protocol every scorer follows."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from bt_insert.errors import InputError
from bt_insert.views import ViewPair


@dataclass(frozen=True)
class Answer:
    """Yes or No to "can the peg be inserted into this hole?", with its probability.

    Attributes:
        yes: True for Yes, False for No.
        probability: Probability of the answer given (of Yes when ``yes``, of No otherwise),
            in [0, 1].
        angle_deg: For a rotation query, the further turn (degrees, counter-clockwise on
            screen) the scorer found the peg needs to fit the view as shown; None when the
            scorer does not measure one (a VLM answers Yes or No only).
    """

    yes: bool
    probability: float
    angle_deg: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.probability) and 0.0 <= self.probability <= 1.0):
            raise InputError(f"Answer: probability must be in [0, 1], got {self.probability}")
        if self.angle_deg is not None and not math.isfinite(self.angle_deg):
            raise InputError(f"Answer: angle_deg must be finite, got {self.angle_deg}")


class Scorer(Protocol):
    """Answers peg-hole queries: which hole mates with the peg, and at which rotation.

    Attributes:
        name: Short identifier used in logs and evaluation tables.
    """

    name: str

    def score_holes(self, peg: ViewPair, holes: Sequence[ViewPair]) -> list[Answer]:
        """Asks, for every candidate hole, whether the peg can be inserted into it.

        Args:
            peg: Cross-sectional and angled views of the grasped peg.
            holes: Views of every candidate hole.

        Returns:
            One answer per hole, in the order of ``holes``.
        """
        ...

    def score_rotations(self, peg: ViewPair, rotations: Sequence[ViewPair]) -> list[Answer]:
        """Asks, for every rotation of the canonical hole image, whether the peg fits as shown.

        Args:
            peg: Views of the grasped peg.
            rotations: One pair per rotation hypothesis: the cross view is the rotated
                canonical hole crop, the angled view is the hole's angled view.

        Returns:
            One answer per rotation, in the order of ``rotations``.
        """
        ...
