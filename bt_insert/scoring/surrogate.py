"""A scorer that makes a vision-language model's mistakes at set rates, around any scorer.

No VLM weights are available to the simulated evaluation, and the weight-free geometric
scorer almost never errs on the simulated scenes, so nothing would show how the retries
trade off against scorer accuracy. :class:`SurrogateScorer` wraps a scorer and turns some
of its answers into the errors the paper reports for LLaVA-OneVision:

* **Identification**: with probability ``1 - identification_accuracy`` per hole query, a
  wrong candidate is put first. Which one is drawn with weights from its visual
  similarity to the inner scorer's best candidate: opening area and elongation (a USB-C
  hole is taken for USB-A, not for a DC jack), multiplied by
  :data:`NEIGHBOUR_WEIGHT` when its crop shows part of another opening (the paper's
  USB-C seen in the USB-A crop).
* **Yaw flips**: with probability ``yaw_flip_rate`` per rotation query of a *keyed* shape,
  the rotation half a turn from the best is put first (the paper's RJ45 latch read upside
  down). A shape is keyed when the inner scorer tells the two apart; flipping a shape that
  is symmetric under half a turn changes nothing, so it is left alone.
* The wrong answer carries a high p(Yes), above the one it displaces, as a VLM's wrong
  answers do; the displaced right answer keeps its own, so it ranks second and a retry
  can recover it.

Errors are drawn from a generator seeded by ``seed`` and the bytes of the query's images,
so a query gets the same answers however often, and in whichever order, it is asked.

The default rates are a model derived from the paper's tables (see docs/evaluation.md,
"The surrogate scorer"), not a measurement of any VLM.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from bt_insert.errors import InputError
from bt_insert.scoring.answer import Answer, Scorer
from bt_insert.scoring.ranking import rank
from bt_insert.views import View, ViewPair

PAPER_IDENTIFICATION_ACCURACY = 37.0 / 41.0
"""Top-1 identification of the paper's Table I over all three sets: (7 + 14 + 16) / 41."""
PAPER_YAW_FLIP_RATE = 10.0 / 41.0
"""Half-turn flips per rotation query of a keyed shape (derivation in docs/evaluation.md)."""
NEIGHBOUR_WEIGHT = 3.0
"""Similarity factor of a candidate whose crop shows part of another opening."""
SIMILARITY_SCALE = 0.5
"""Log-ratio of area or elongation at which the similarity falls to 1/e."""
SYMMETRY_TOLERANCE = 0.1
"""Probabilities of Yes this close count as the inner scorer not telling two rotations apart."""
_BELOW_PLATE_MM = 1.0
"""Depth beyond the crop's surface at which a pixel lies inside an opening."""


def opening_descriptor(view: View) -> tuple[float, float] | None:
    """Area and elongation of the opening in a cross view, as the scorer sees it.

    Args:
        view: A hole's cross view.

    Returns:
        ``(area, elongation)``, the area in mm^2 when the view has a scale (pixels
        otherwise) and the elongation as the minimum-area rectangle's long side over its
        short one; None when the view has no mask or an empty one.
    """
    if view.mask is None or not view.mask.any():
        return None
    points = np.argwhere(view.mask)[:, ::-1].astype(np.float32)
    (_, _), (w, h), _ = cv2.minAreaRect(points)
    scale = view.mm_per_px or 1.0
    area = float(np.count_nonzero(view.mask)) * scale * scale
    long_side, short_side = max(w, h) + 1.0, min(w, h) + 1.0
    return area, long_side / short_side


def shows_neighbour(view: View) -> bool:
    """Whether a hole's cross view shows part of an opening other than its own.

    Pixels deeper than the crop's surface (its median depth) by :data:`_BELOW_PLATE_MM`
    outside the view's own (dilated) mask form an opening when they add up to at least a
    quarter of the view's own opening.

    Args:
        view: A hole's cross view.

    Returns:
        True when another opening shows; False without depth or mask.
    """
    if view.depth_mm is None or view.mask is None or not view.mask.any():
        return False
    depth = view.depth_mm
    valid = depth > 0
    if not valid.any():
        return False
    surface = float(np.median(depth[valid]))
    own = cv2.dilate(view.mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    deeper = valid & (depth > surface + _BELOW_PLATE_MM) & ~own
    count, _, stats, _ = cv2.connectedComponentsWithStats(deeper.astype(np.uint8))
    largest = int(stats[1:, cv2.CC_STAT_AREA].max()) if count > 1 else 0
    return bool(largest >= 0.25 * np.count_nonzero(view.mask))


def similarity(a: tuple[float, float] | None, b: tuple[float, float] | None) -> float:
    """Visual similarity of two openings from their descriptors, in (0, 1].

    Args:
        a: ``(area, elongation)`` of one opening, or None when unknown.
        b: The other.

    Returns:
        ``exp(-(|ln area ratio| + |ln elongation ratio|) / SIMILARITY_SCALE)``; 1 when
        either is unknown (nothing tells them apart).
    """
    if a is None or b is None:
        return 1.0
    distance = abs(math.log(max(a[0], 1e-9) / max(b[0], 1e-9))) + abs(math.log(a[1] / b[1]))
    return math.exp(-distance / SIMILARITY_SCALE)


def confusion_weights(holes: Sequence[ViewPair], best: int) -> NDArray[np.float64]:
    """How likely each other candidate is to be taken for the best one.

    Args:
        holes: Views of every candidate.
        best: Index of the inner scorer's best candidate.

    Returns:
        Normalised weights, 0 at ``best``.
    """
    descriptors = [opening_descriptor(pair.cross) for pair in holes]
    weights = np.zeros(len(holes))
    for index, pair in enumerate(holes):
        if index == best:
            continue
        weights[index] = similarity(descriptors[best], descriptors[index])
        if shows_neighbour(pair.cross):
            weights[index] *= NEIGHBOUR_WEIGHT
    total = weights.sum()
    return weights / total if total > 0 else weights


def wrong_answer(displaced: Answer, own: Answer, u: float) -> Answer:
    """A confident Yes that outranks the answer it displaces.

    Args:
        displaced: The answer that was first.
        own: The inner scorer's answer for the candidate that now comes first (its
            residual angle is kept).
        u: A uniform draw in [0, 1).

    Returns:
        Yes with a probability between the displaced one's p(Yes) (at least 0.5) and 1.
    """
    floor = displaced.probability if displaced.yes else 0.5
    p = floor + (1.0 - floor) * (0.05 + 0.9 * u)
    return Answer(yes=True, probability=p, angle_deg=own.angle_deg)


class SurrogateScorer:
    """Injects identification confusions and yaw flips into another scorer's answers.

    Args:
        inner: The scorer whose answers are taken as right.
        identification_accuracy: Probability that a hole query keeps the inner best first.
        yaw_flip_rate: Probability that a keyed shape's rotation query puts the half-turn
            flip first.
        seed: Seed mixed with each query's image bytes.

    Raises:
        InputError: If a rate lies outside [0, 1].
    """

    def __init__(
        self,
        inner: Scorer,
        *,
        identification_accuracy: float = PAPER_IDENTIFICATION_ACCURACY,
        yaw_flip_rate: float = PAPER_YAW_FLIP_RATE,
        seed: int = 0,
    ) -> None:
        for key, value in (
            ("identification_accuracy", identification_accuracy),
            ("yaw_flip_rate", yaw_flip_rate),
        ):
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise InputError(f"scoring.surrogate.{key} must be in [0, 1], got {value}")
        self.inner = inner
        self.name = f"surrogate({inner.name})"
        self.identification_accuracy = identification_accuracy
        self.yaw_flip_rate = yaw_flip_rate
        self.seed = seed

    def _generator(
        self, query: str, peg: ViewPair, pairs: Sequence[ViewPair]
    ) -> np.random.Generator:
        digest = zlib.crc32(query.encode())
        for view in (peg.cross, *(pair.cross for pair in pairs)):
            digest = zlib.crc32(np.ascontiguousarray(view.image).data, digest)
        return np.random.default_rng([self.seed & 0xFFFFFFFF, digest])

    def score_holes(self, peg: ViewPair, holes: Sequence[ViewPair]) -> list[Answer]:
        """The inner answers, with the best displaced by a similar hole at the error rate.

        Args:
            peg: Views of the peg.
            holes: Views of every candidate hole.

        Returns:
            One answer per hole.
        """
        answers = list(self.inner.score_holes(peg, holes))
        if len(answers) < 2:
            return answers
        rng = self._generator("holes", peg, holes)
        error, pick, level = rng.random(3)
        if error >= 1.0 - self.identification_accuracy:
            return answers
        best = rank(answers)[0]
        weights = confusion_weights(holes, best)
        if not weights.any():
            return answers
        confuser = int(np.searchsorted(np.cumsum(weights), pick * weights.sum(), side="right"))
        confuser = min(confuser, len(answers) - 1)
        answers[confuser] = wrong_answer(answers[best], answers[confuser], float(level))
        return answers

    def score_rotations(self, peg: ViewPair, rotations: Sequence[ViewPair]) -> list[Answer]:
        """The inner answers, with a keyed shape's best flipped half a turn at the flip rate.

        The rotations are taken to be evenly spaced over the full turn, as the executive
        asks them, so the half-turn partner of rotation ``i`` of ``n`` is ``i + n / 2``.

        Args:
            peg: Views of the peg.
            rotations: One pair per rotation hypothesis.

        Returns:
            One answer per rotation.
        """
        answers = list(self.inner.score_rotations(peg, rotations))
        n = len(answers)
        if n < 2 or n % 2:
            return answers
        rng = self._generator("rotations", peg, rotations)
        flip, level = rng.random(2)
        if flip >= self.yaw_flip_rate:
            return answers
        best = rank(answers)[0]
        partner = (best + n // 2) % n
        if _p_yes(answers[partner]) >= _p_yes(answers[best]) - SYMMETRY_TOLERANCE:
            return answers  # symmetric under half a turn: a flip is no error
        answers[partner] = wrong_answer(answers[best], answers[partner], float(level))
        return answers


def _p_yes(answer: Answer) -> float:
    return answer.probability if answer.yes else 1.0 - answer.probability
