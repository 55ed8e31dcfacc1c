"""The weight-free default scorer: does the peg's cross-section fill the hole's opening?

Both cross views are turned into two maps at an absolute scale (millimetres per grid cell):

* the *outline*: the filled opening of the hole, or the filled tip face of the peg;
* the *fill*: where mating peg material goes. For a hole that is the free space of the
  opening (a solid tongue inside the cavity is not free); for a peg it is its solid material
  (a recess that takes the hole's tongue is not solid). A keyed pair only matches when these
  agree, which tells a USB-A plug from the same plug turned over.

The peg camera looks up at the tip, so its raw image is the mirror image of the mating
hole seen from above. Perception's peg views (``peg_views_from_camera``) are already
mirrored back; ``peg_mirror`` un-mirrors views that are not (files shot from below). The
peg maps are then rotated and shifted over the hole maps, and the best soft
intersection-over-union, reduced by any collision of peg material with hole material,
becomes Yes or No with a logistic probability. Only the views are used: no names, no
scene knowledge.

Regions come from the view's mask, else its depth, else its colour image; depth and mask
regions are trimmed to the colour image's object when the two agree, because depth
dropouts along edges widen openings. Missing depth next to valid depth takes its
neighbours' class; missing depth far from any is open space in a hole and recess in a peg.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from bt_insert.errors import InputError
from bt_insert.perception.masks import (
    close_mask,
    convex_hull_mask,
    dilate_mask,
    disc,
    fill_holes,
    open_mask,
    remove_specks,
)
from bt_insert.scoring.answer import Answer
from bt_insert.views import View, ViewPair

BoolMap = NDArray[np.bool_]
FloatMap = NDArray[np.float32]
Mirror = Literal["horizontal", "vertical", "none"]

_NORMALISED_AREA_CELLS = 2000.0
_ANGLE_REFINE_DEG = 6.0
"""Half-width of the unweighted angle search around a weighted rotation fit."""
"""Outline area (grid cells) both views are scaled to when a view has no mm_per_px."""


@dataclass(frozen=True)
class Silhouette:
    """Outline and fill maps of one cross view, resampled to the scorer's grid.

    Attributes:
        outline: (H, W) float map in [0, 1], the filled opening or tip face.
        fill: (H, W) float map in [0, 1] where mating peg material goes.
        structured: True when the internal structure is known (depth or a mask with
            interior holes); without it ``fill`` equals ``outline`` and is not compared.
    """

    outline: FloatMap
    fill: FloatMap
    structured: bool

    @property
    def centroid(self) -> tuple[float, float]:
        """Outline centroid (x, y) in grid cells."""
        total = float(self.outline.sum())
        ys, xs = np.indices(self.outline.shape)
        return float((xs * self.outline).sum() / total), float((ys * self.outline).sum() / total)

    @property
    def radius(self) -> float:
        """Largest distance from the centroid to an outline cell, in grid cells."""
        cx, cy = self.centroid
        ys, xs = np.nonzero(self.outline > 0)
        return float(np.hypot(xs - cx, ys - cy).max()) + 1.0


@dataclass(frozen=True)
class Fit:
    """The best placement of a peg over a hole.

    Attributes:
        score: Fit score in [0, 1]: the outline IoU, averaged with the fill IoU when both
            sides have internal structure, times ``exp(-collision_weight * collision)``
            (and times the misalignment weight when the fit was asked for one).
        outline_iou: Soft IoU of the outlines.
        fill_iou: Soft IoU of the fill maps (equals ``outline_iou`` without structure).
        collision: Fraction of the peg's material that lies on hole material farther than
            the tolerance from any free space.
        angle_deg: Rotation of the un-mirrored peg, counter-clockwise on screen.
        offset_mm: Shift (x right, y down) of the peg centroid from the hole centroid.
    """

    score: float
    outline_iou: float
    fill_iou: float
    collision: float
    angle_deg: float
    offset_mm: tuple[float, float]


def central_component(mask: BoolMap, min_area_px: int) -> BoolMap:
    """Keeps the connected component nearest the image centre.

    Crops are centred on their object, while neighbours may show at the border (the
    paper's USB-C seen inside the USB-A crop). Components smaller than ``min_area_px``
    are noise.

    Args:
        mask: (H, W) bool map.
        min_area_px: Smallest component kept.

    Returns:
        The chosen component, or an all-False map when there is none.
    """
    count, labels, stats, _ = cv2.connectedComponentsWithStats(
        mask.astype(np.uint8), connectivity=8
    )
    h, w = mask.shape
    ys, xs = np.indices((h, w))
    distance = np.hypot(xs - (w - 1) / 2.0, ys - (h - 1) / 2.0)
    nearest = np.full(count, np.inf)
    np.minimum.at(nearest, np.asarray(labels, np.int64).ravel(), distance.ravel())
    best, best_key = 0, (math.inf, 0.0)
    for label in range(1, count):
        area = float(stats[label, cv2.CC_STAT_AREA])
        if area < min_area_px:
            continue
        # Within two pixels counts as touching the centre; then the larger wins.
        key = (max(nearest[label], 2.0), -area)
        if key < best_key:
            best, best_key = label, key
    if best == 0:
        return np.zeros_like(mask, dtype=bool)
    return np.asarray(labels == best)


def _image_foreground(image: NDArray[np.uint8]) -> BoolMap:
    """Otsu split of the grey image; the class that covers less of the border is the object."""
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    _, dark = cv2.threshold(grey, 0, 1, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    dark_mask = dark.astype(bool)
    border = np.ones_like(dark_mask)
    border[2:-2, 2:-2] = False
    return dark_mask if dark_mask[border].mean() < 0.5 else ~dark_mask


def _band_px(params: SilhouetteParams, mm_per_px: float) -> int:
    return max(1, round(params.dropout_band_mm / mm_per_px))


def classify_missing(classes: BoolMap, valid: BoolMap, band_px: int) -> BoolMap:
    """Gives missing-depth pixels near valid ones the class of their nearest valid pixel.

    Args:
        classes: (H, W) per-pixel class, meaningful where ``valid``.
        valid: Pixels with depth.
        band_px: Largest distance to a valid pixel for a missing pixel to be classified.

    Returns:
        The classes; missing pixels farther than ``band_px`` are False.
    """
    if valid.all() or not valid.any():
        return classes
    missing = (~valid).astype(np.uint8)
    distance, labels = cv2.distanceTransformWithLabels(
        missing, cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL
    )
    # Label i is the i-th valid pixel in row-major order.
    valid_classes = np.concatenate([[False], classes[valid]])
    nearest = valid_classes[np.asarray(labels, np.int64)]
    near_edge = (~valid) & (np.asarray(distance) <= band_px)
    return np.asarray(np.where(near_edge, nearest, classes & valid))


def _refine_with_image(region: BoolMap, image: NDArray[np.uint8]) -> BoolMap:
    """Trims a depth- or mask-based region to the object in the image when they agree.

    Depth edges lose pixels to dropouts, which widens openings; the colour image keeps
    the edge. The trimmed region is used only when it keeps most of the region.
    """
    refined = region & _image_foreground(image)
    return refined if refined.sum() >= 0.5 * region.sum() else region


def _border_median(depth: NDArray[np.float32]) -> float | None:
    h, w = depth.shape
    band = max(1, min(h, w) // 10)
    ring = np.concatenate(
        [
            depth[:band].ravel(),
            depth[-band:].ravel(),
            depth[:, :band].ravel(),
            depth[:, -band:].ravel(),
        ]
    )
    ring = ring[ring > 0]
    return float(np.median(ring)) if ring.size else None


@dataclass(frozen=True)
class SilhouetteParams:
    """Thresholds of silhouette extraction (mm unless stated).

    Attributes:
        below_plate_mm: Depth below the plate plane that makes a pixel part of an opening.
        solid_depth_mm: Hole material within this depth below the plate blocks a peg.
        tip_span_mm: Peg material within this distance of the tip is solid; deeper inside
            the outline is a recess (the cavity a receptacle's tongue goes into). The same
            depth as ``solid_depth_mm``: a latch set back 2 mm is material, a tongue's
            cavity is not.
        close_mm: Gaps narrower than about twice this are bridged in outlines.
        min_feature_mm2: Internal features smaller than this are noise.
        dropout_band_mm: Missing depth this close to valid depth is an edge dropout.
    """

    below_plate_mm: float = 1.0
    solid_depth_mm: float = 3.0
    tip_span_mm: float = 3.0
    close_mm: float = 0.6
    min_feature_mm2: float = 1.0
    dropout_band_mm: float = 0.4


def hole_maps(
    view: View, params: SilhouetteParams, mm_per_px: float
) -> tuple[BoolMap, BoolMap, bool]:
    """Outline and free space of a hole's cross view, in the view's pixels.

    Args:
        view: Top-down view of the hole.
        params: Extraction thresholds.
        mm_per_px: Scale used for the morphology radii.

    Returns:
        ``(outline, free, structured)``.
    """
    depth = view.depth_mm
    plate = _border_median(depth) if depth is not None else None
    blocked = below_plate = None
    if depth is not None and plate is not None:
        valid = depth > 0
        shallow = valid & (depth <= plate + params.solid_depth_mm)
        # Missing depth deep in a slot is open space; next to valid pixels it is an edge
        # dropout and belongs with its neighbours.
        blocked = classify_missing(shallow, valid, _band_px(params, mm_per_px))
        below_plate = valid & (depth > plate + params.below_plate_mm)
    if view.mask is not None:
        opening = view.mask.astype(bool)
    elif blocked is not None and below_plate is not None:
        opening = ~blocked | below_plate
    else:
        opening = _image_foreground(view.image)
    opening = _refine_with_image(opening, view.image)
    return _outline_and_fill(opening, blocked=blocked, params=params, mm_per_px=mm_per_px)


def peg_maps(
    view: View, params: SilhouetteParams, mm_per_px: float
) -> tuple[BoolMap, BoolMap, bool]:
    """Outline and solid material of a peg's cross view (seen from below), in pixels.

    With depth, the cross-section is the plug's mating front: the material within
    ``tip_span_mm`` of the tip (shell, insert, a set-back latch), with the recesses it
    frames, also those open to its edge. The housing behind the front, which no opening
    takes, is left out. Without depth the view's mask or its colour image gives the
    outline.

    Args:
        view: View of the peg tip from below.
        params: Extraction thresholds.
        mm_per_px: Scale used for the morphology radii.

    Returns:
        ``(outline, solid, structured)``, still mirrored as seen.
    """
    depth = view.depth_mm
    tip = None
    if depth is not None and np.any(depth > 0):
        tip = float(np.percentile(depth[depth > 0], 1.0))
    if depth is None or tip is None:
        face = view.mask.astype(bool) if view.mask is not None else _image_foreground(view.image)
        face = _refine_with_image(face, view.image)
        return _outline_and_fill(face, blocked=None, params=params, mm_per_px=mm_per_px)
    valid = depth > 0
    near = classify_missing(
        valid & (depth <= tip + params.tip_span_mm), valid, _band_px(params, mm_per_px)
    )
    near = _refine_with_image(near, view.image)
    recesses = _framed_recesses(depth, tip, near, params, mm_per_px)
    # A recess is the opposite of a tongue: not-solid pixels inside the tip outline.
    return _outline_and_fill(near | recesses, blocked=~near, params=params, mm_per_px=mm_per_px)


def _framed_recesses(
    depth: NDArray[np.float32],
    tip: float,
    front: BoolMap,
    params: SilhouetteParams,
    mm_per_px: float,
) -> BoolMap:
    """The peg parts behind the front that belong to its cross-section.

    Deeper material (nearer than the background) touching the front counts when it is
    smaller than half the front and lies within the front's convex hull: a recess open to
    the edge (the cavity of a key). Outside the hull deeper material is the housing, or a
    part set back further than the front: neither enters the opening first.

    Returns:
        The recess pixels.
    """
    empty = np.zeros_like(front, dtype=bool)
    background = _border_median(depth)
    close_px = max(1, round(params.close_mm / mm_per_px))
    min_area_px = max(1, round(params.min_feature_mm2 / mm_per_px**2))
    outline = fill_holes(central_component(close_mask(front, close_px), min_area_px))
    if background is None or not outline.any():
        return empty
    deeper = (depth > tip + params.tip_span_mm) & (depth < background - 1.0) & ~outline
    count, labels, stats, _ = cv2.connectedComponentsWithStats(
        deeper.astype(np.uint8), connectivity=8
    )
    near_front = dilate_mask(outline, 2)
    hull = convex_hull_mask(outline)
    limit = 0.5 * float(outline.sum())
    recesses = empty.copy()
    for label in range(1, count):
        area = float(stats[label, cv2.CC_STAT_AREA])
        if area < min_area_px or area > limit:
            continue
        part = labels == label
        if (part & near_front).any() and (part & hull).sum() >= 0.9 * area:
            recesses |= part
    return recesses


def _outline_and_fill(
    region: BoolMap, blocked: BoolMap | None, params: SilhouetteParams, mm_per_px: float
) -> tuple[BoolMap, BoolMap, bool]:
    """Shared part of hole and peg extraction.

    ``region`` is the opening (hole) or tip face (peg); ``blocked`` marks pixels that are
    not available to mating material (hole solid, peg recess), from depth.
    """
    close_px = max(1, round(params.close_mm / mm_per_px))
    min_area_px = max(1, round(params.min_feature_mm2 / mm_per_px**2))
    closed = close_mask(region, close_px)
    component = central_component(closed, min_area_px)
    if not component.any():
        return component, component, False
    outline = fill_holes(component)
    interior_holes = outline & ~closed
    fill = outline & ~interior_holes
    structured = bool(interior_holes.sum() >= min_area_px)
    if blocked is not None:
        fill &= ~blocked
        structured = True
    # Specks of blocked pixels along walls are mixed depth, not features.
    open_px = max(1, round(0.5 * params.close_mm / mm_per_px))
    features = remove_specks(open_mask(outline & ~fill, open_px), min_area_px)
    return outline, outline & ~features, structured


def _mirror(mask: BoolMap, mirror: Mirror) -> BoolMap:
    if mirror == "horizontal":
        return mask[:, ::-1]
    if mirror == "vertical":
        return mask[::-1, :]
    return mask


def _resample(outline: BoolMap, fill: BoolMap, structured: bool, scale: float) -> Silhouette:
    """Resizes both maps by ``scale`` (grid cells per pixel) into coverage fractions."""
    h, w = outline.shape
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    stacked = np.dstack([outline, fill]).astype(np.float32)
    interpolation = cv2.INTER_AREA if scale < 1.0 else cv2.INTER_LINEAR
    resized = cv2.resize(stacked, size, interpolation=interpolation)
    return Silhouette(
        outline=np.ascontiguousarray(resized[:, :, 0]),
        fill=np.ascontiguousarray(resized[:, :, 1]),
        structured=structured,
    )


def _soft_iou(a: FloatMap, b: FloatMap) -> float:
    union = float(np.maximum(a, b).sum())
    return float(np.minimum(a, b).sum()) / union if union > 0 else 0.0


class GeometricScorer:
    """Scores peg-hole pairs by fitting the peg's cross-section into the hole's opening.

    Args:
        grid_mm: Cell size of the common grid both views are resampled to.
        yes_threshold: Fit score at which Yes and No are equally likely.
        temperature: Width of the logistic that maps the fit score to a probability.
        peg_mirror: How the peg's cross view is mirrored relative to the hole's (the peg
            camera looks up at the tip).
        rotation_step_deg: Angle step of the coarse search over all rotations.
        max_rotation_error_deg: Largest misalignment searched when ranking the rotations of
            a canonical crop. The canonical axis of a shape that is not a rectangle can be
            anywhere within 45 degrees of its true axis, so the default lets the four
            rotations share the full turn.
        misalignment_sigma_deg: Width of the Gaussian weight on the residual angle of a
            rotation hypothesis.
        max_offset_mm: Largest centroid shift searched.
        collision_tolerance_mm: Peg material this close to the hole's free space does not
            collide (pixelisation, clearance).
        collision_weight: Decay rate of the score with the colliding peg fraction. A peg that
            overlaps hole material cannot go in however well the rest matches, so this is
            large; it stays a smooth decay so that poor candidates are still ordered.
        params: Silhouette extraction thresholds.

    Raises:
        InputError: If a parameter is out of range.
    """

    name = "geometric"

    def __init__(
        self,
        *,
        grid_mm: float = 0.2,
        yes_threshold: float = 0.75,
        temperature: float = 0.05,
        peg_mirror: Mirror = "none",
        rotation_step_deg: float = 5.0,
        max_rotation_error_deg: float = 45.0,
        misalignment_sigma_deg: float = 25.0,
        max_offset_mm: float = 0.4,
        collision_tolerance_mm: float = 0.3,
        collision_weight: float = 10.0,
        params: SilhouetteParams | None = None,
    ) -> None:
        if min(grid_mm, temperature, rotation_step_deg, misalignment_sigma_deg) <= 0:
            raise InputError(
                "GeometricScorer: grid_mm, temperature, rotation_step_deg and "
                "misalignment_sigma_deg must be positive"
            )
        if not 0.0 < yes_threshold < 1.0:
            raise InputError(
                f"GeometricScorer: yes_threshold must be in (0, 1), got {yes_threshold}"
            )
        if min(max_rotation_error_deg, max_offset_mm, collision_tolerance_mm, collision_weight) < 0:
            raise InputError(
                "GeometricScorer: max_rotation_error_deg, max_offset_mm, "
                "collision_tolerance_mm and collision_weight must be >= 0"
            )
        self.grid_mm = grid_mm
        self.yes_threshold = yes_threshold
        self.temperature = temperature
        self.peg_mirror: Mirror = peg_mirror
        self.rotation_step_deg = rotation_step_deg
        self.max_rotation_error_deg = max_rotation_error_deg
        self.misalignment_sigma_deg = misalignment_sigma_deg
        self.max_offset_mm = max_offset_mm
        self.collision_tolerance_mm = collision_tolerance_mm
        self.collision_weight = collision_weight
        self.params = params or SilhouetteParams()

    def score_holes(self, peg: ViewPair, holes: Sequence[ViewPair]) -> list[Answer]:
        """Fits the peg into each hole over all rotations.

        Args:
            peg: Views of the peg; only the cross view is used.
            holes: Views of the candidate holes; only the cross views are used.

        Returns:
            One answer per hole.

        Raises:
            InputError: If no peg cross-section can be found in the peg's cross view.
        """
        full_turn = np.arange(0.0, 360.0, self.rotation_step_deg)
        return [self._answer(self.fit(peg.cross, hole.cross, full_turn).score) for hole in holes]

    def score_rotations(self, peg: ViewPair, rotations: Sequence[ViewPair]) -> list[Answer]:
        """Fits the peg into each rotated canonical hole crop near that rotation.

        The executive inserts at the hypothesis' yaw without correcting it, so a fit that
        needs the peg turned further is worth less: the fit score is weighted by a
        Gaussian of the residual angle (``misalignment_sigma_deg``). For a five-pointed
        star every rotation fits after some turn, and the one needing the least wins.

        Args:
            peg: Views of the peg; only the cross view is used.
            rotations: Rotated canonical hole crops (cross views) with the hole's angled view.

        Returns:
            One answer per rotation, each with the residual angle of its best fit
            (``angle_deg``), which the ``fine`` yaw candidates add to the hypothesis.

        Raises:
            InputError: If no peg cross-section can be found in the peg's cross view.
        """
        limit = self.max_rotation_error_deg
        step = min(self.rotation_step_deg, max(limit, 1e-9))
        near_zero = np.arange(-limit, limit + 1e-9, step) if limit > 0 else np.zeros(1)
        sigma = self.misalignment_sigma_deg
        answers = []
        for rotation in rotations:
            fit = self.fit(peg.cross, rotation.cross, near_zero, sigma)
            answers.append(self._answer(fit.score, fit.angle_deg))
        return answers

    def silhouettes(self, peg: View, hole: View) -> tuple[Silhouette, Silhouette]:
        """Extracts both silhouettes on the common grid, the peg un-mirrored.

        When either view lacks ``mm_per_px`` both are scaled to the same outline area, so
        only the shapes are compared.

        Args:
            peg: Cross view of the peg tip (from below).
            hole: Cross view of the hole (from above).

        Returns:
            ``(peg_silhouette, hole_silhouette)``; a hole without a detectable opening has an
            empty outline.

        Raises:
            InputError: If no peg cross-section is found.
        """
        peg_scale = peg.mm_per_px or 1.0
        hole_scale = hole.mm_per_px or 1.0
        peg_outline, peg_fill, peg_structured = peg_maps(peg, self.params, peg_scale)
        if not peg_outline.any():
            raise InputError("GeometricScorer: no peg cross-section found in the peg's cross view")
        hole_outline, hole_fill, hole_structured = hole_maps(hole, self.params, hole_scale)
        peg_outline = _mirror(peg_outline, self.peg_mirror)
        peg_fill = _mirror(peg_fill, self.peg_mirror)
        if peg.mm_per_px is not None and hole.mm_per_px is not None:
            peg_cells = peg.mm_per_px / self.grid_mm
            hole_cells = hole.mm_per_px / self.grid_mm
        else:
            peg_cells = math.sqrt(_NORMALISED_AREA_CELLS / peg_outline.sum())
            hole_cells = math.sqrt(_NORMALISED_AREA_CELLS / max(1, int(hole_outline.sum())))
        return (
            _resample(peg_outline, peg_fill, peg_structured, peg_cells),
            _resample(hole_outline, hole_fill, hole_structured, hole_cells),
        )

    def fit(
        self,
        peg: View,
        hole: View,
        angles_deg: NDArray[np.float64],
        misalignment_sigma_deg: float | None = None,
    ) -> Fit:
        """Finds the best placement of the peg over the hole.

        A coarse pass tries every angle at zero offset, the three best angles are refined
        with finer angles, then small centroid offsets are tried around the best.

        Args:
            peg: Cross view of the peg tip (from below).
            hole: Cross view of the hole (from above).
            angles_deg: Coarse rotation angles of the un-mirrored peg to try.
            misalignment_sigma_deg: When given, the score is weighted by a Gaussian of the
                rotation angle, so that among equal fits the least turned one wins (a round
                peg fits at every angle).

        Returns:
            The best fit; score 0 when the hole view shows no opening.

        Raises:
            InputError: If no peg cross-section is found.
        """
        peg_sil, hole_sil = self.silhouettes(peg, hole)
        if hole_sil.outline.sum() < 1.0:
            return Fit(0.0, 0.0, 0.0, 1.0, 0.0, (0.0, 0.0))
        compare_fill = peg_sil.structured and hole_sil.structured
        canvas = _Canvas(peg_sil, hole_sil)
        reach = canvas.hole.fill if compare_fill else canvas.hole.outline
        tolerance_px = round(self.collision_tolerance_mm / self.grid_mm)
        if tolerance_px > 0:
            reach = np.asarray(cv2.dilate(reach, disc(tolerance_px)), np.float32)

        def evaluate(angle: float, dx: float, dy: float, weighted: bool = True) -> Fit:
            outline, fill = canvas.place_peg(angle, dx, dy)
            outline_iou = _soft_iou(outline, canvas.hole.outline)
            fill_iou = _soft_iou(fill, canvas.hole.fill) if compare_fill else outline_iou
            material = fill if compare_fill else outline
            collision = float(np.clip(material - reach, 0.0, None).sum()) / max(
                float(material.sum()), 1e-9
            )
            score = 0.5 * (outline_iou + fill_iou) * math.exp(-self.collision_weight * collision)
            if weighted and misalignment_sigma_deg is not None:
                score *= math.exp(-0.5 * (angle / misalignment_sigma_deg) ** 2)
            offset = (dx * self.grid_mm, dy * self.grid_mm)
            return Fit(score, outline_iou, fill_iou, collision, float(angle), offset)

        coarse = sorted((evaluate(float(a), 0.0, 0.0) for a in angles_deg), key=lambda f: -f.score)
        step = float(angles_deg[1] - angles_deg[0]) if len(angles_deg) > 1 else 0.0
        best = coarse[0]
        if step > 0:
            for seed in coarse[:3]:
                for delta in np.linspace(-step / 2.0, step / 2.0, 5):
                    candidate = evaluate(seed.angle_deg + float(delta), 0.0, 0.0)
                    best = candidate if candidate.score > best.score else best
        shift = self.max_offset_mm / self.grid_mm
        if shift > 0:
            angle = best.angle_deg
            for dx in np.linspace(-shift, shift, 3):
                for dy in np.linspace(-shift, shift, 3):
                    candidate = evaluate(angle, float(dx), float(dy))
                    best = candidate if candidate.score > best.score else best
        if misalignment_sigma_deg is not None:
            # The weight pulls the best angle towards zero, by degrees where the fit is
            # flat (a round part keyed by a flat): the angle reported is the unweighted
            # optimum near it, the score stays the weighted one.
            dx, dy = (o / self.grid_mm for o in best.offset_mm)
            near = [
                evaluate(best.angle_deg + float(d), dx, dy, weighted=False)
                for d in np.arange(-_ANGLE_REFINE_DEG, _ANGLE_REFINE_DEG + 1e-9, 0.5)
            ]
            unweighted = max(near, key=lambda f: f.score)
            # An optimum on the window's edge is no optimum near this fit: keep its angle.
            if abs(unweighted.angle_deg - best.angle_deg) < _ANGLE_REFINE_DEG - 0.25:
                best = replace(best, angle_deg=unweighted.angle_deg)
        return best

    def probability_of_yes(self, score: float) -> float:
        """Logistic map from a fit score to the probability that the peg fits.

        Args:
            score: Fit score in [0, 1].

        Returns:
            Probability of Yes.
        """
        return 1.0 / (1.0 + math.exp(-(score - self.yes_threshold) / self.temperature))

    def _answer(self, score: float, angle_deg: float | None = None) -> Answer:
        p_yes = self.probability_of_yes(score)
        return (
            Answer(yes=True, probability=p_yes, angle_deg=angle_deg)
            if p_yes >= 0.5
            else Answer(yes=False, probability=1.0 - p_yes, angle_deg=angle_deg)
        )


class _Canvas:
    """A square canvas with the hole maps centred, onto which the peg maps are placed."""

    def __init__(self, peg: Silhouette, hole: Silhouette) -> None:
        size = 2 * math.ceil(max(peg.radius, hole.radius)) + 5
        self.size = size
        self.centre = (size - 1) / 2.0
        hx, hy = hole.centroid
        shift = np.array([[1.0, 0.0, self.centre - hx], [0.0, 1.0, self.centre - hy]])
        outline, fill = self._warp(hole, shift)
        self.hole = Silhouette(outline=outline, fill=fill, structured=hole.structured)
        self._peg = peg
        self._peg_centroid = peg.centroid

    def _warp(
        self, silhouette: Silhouette, matrix: NDArray[np.float64]
    ) -> tuple[FloatMap, FloatMap]:
        stacked = np.dstack([silhouette.outline, silhouette.fill])
        warped = cv2.warpAffine(
            stacked, matrix, (self.size, self.size), flags=cv2.INTER_LINEAR, borderValue=(0.0, 0.0)
        )
        return np.ascontiguousarray(warped[:, :, 0]), np.ascontiguousarray(warped[:, :, 1])

    def place_peg(self, angle_deg: float, dx: float, dy: float) -> tuple[FloatMap, FloatMap]:
        """Peg maps rotated about their centroid by ``angle_deg`` and centred plus (dx, dy)."""
        px, py = self._peg_centroid
        matrix = np.asarray(cv2.getRotationMatrix2D((px, py), angle_deg, 1.0), np.float64)
        matrix[0, 2] += self.centre - px + dx
        matrix[1, 2] += self.centre - py + dy
        return self._warp(self._peg, matrix)
