"""Morphology on bool masks: enclosed regions, hole filling, closing, opening and rings.

Shared by perception (hole masks) and the geometric scorer (silhouettes).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

Mask = NDArray[np.bool_]


def disc(radius_px: int) -> NDArray[np.uint8]:
    """Elliptic structuring element of the given radius."""
    size = (2 * radius_px + 1, 2 * radius_px + 1)
    return np.asarray(cv2.getStructuringElement(cv2.MORPH_ELLIPSE, size), dtype=np.uint8)


def enclosed_pixels(surface: Mask) -> Mask:
    """Pixels outside ``surface`` that ``surface`` surrounds (cannot reach the image border).

    Args:
        surface: (H, W) bool mask.

    Returns:
        (H, W) bool mask of the enclosed pixels.
    """
    h, w = surface.shape
    free = np.ones((h + 2, w + 2), dtype=np.uint8)
    free[1:-1, 1:-1] = ~surface
    return _unreached_free(free)


def _unreached_free(free: NDArray[np.uint8]) -> Mask:
    # Floods the free (1) pixels of a padded map from its corner, 4-connected so a
    # diagonal gap in the surface does not let the outside in; returns the interior's
    # free pixels the flood did not reach.
    cv2.floodFill(free, None, (0, 0), 2, flags=4)
    return np.asarray(free[1:-1, 1:-1] == 1)


def fill_holes(mask: Mask) -> Mask:
    """The mask with every region it encloses added."""
    return mask | enclosed_pixels(mask)


def remove_specks(mask: Mask, min_pixels: int) -> Mask:
    """The mask without its 8-connected groups of fewer than ``min_pixels`` pixels."""
    if not mask.any():
        return mask.copy()
    _, labels, stats, _ = cv2.connectedComponentsWithStats(
        np.ascontiguousarray(mask).view(np.uint8), connectivity=8
    )
    small = stats[:, cv2.CC_STAT_AREA] < min_pixels
    small[0] = False
    if not small.any():
        return mask.copy()
    return np.asarray(mask & ~small[np.asarray(labels)])


def close_mask(mask: Mask, radius_px: int) -> Mask:
    """Morphological closing: bridges gaps narrower than about ``2 * radius_px``."""
    if radius_px <= 0:
        return mask.copy()
    pad = radius_px + 1
    padded = cv2.copyMakeBorder(
        np.ascontiguousarray(mask).view(np.uint8), pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=0
    )
    closed = cv2.morphologyEx(padded, cv2.MORPH_CLOSE, disc(radius_px))
    return np.asarray(closed[pad:-pad, pad:-pad] != 0)


def open_mask(mask: Mask, radius_px: int) -> Mask:
    """Morphological opening: removes parts narrower than about ``2 * radius_px``.

    The image border does not erode: a part cut by the border survives if it is wide.
    """
    if radius_px <= 0:
        return mask.copy()
    opened = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, disc(radius_px))
    return opened.astype(bool)


def dilate_mask(mask: Mask, radius_px: int) -> Mask:
    """Morphological dilation by a disc."""
    if radius_px <= 0:
        return mask.copy()
    return cv2.dilate(mask.astype(np.uint8), disc(radius_px)).astype(bool)


def ring_around(mask: Mask, gap_px: int, width_px: int) -> Mask:
    """Pixels between ``gap_px`` and ``gap_px + width_px`` outside a mask.

    Args:
        mask: (H, W) bool mask.
        gap_px: Pixels skipped next to the mask.
        width_px: Ring width.

    Returns:
        (H, W) bool ring.
    """
    return dilate_mask(mask, gap_px + width_px) & ~dilate_mask(mask, gap_px)


def refine_by_intensity(
    gray: NDArray[np.float32],
    mask: Mask,
    ring: Mask,
    min_contrast: float,
    reach_px: int = 2,
) -> Mask | None:
    """Redraws an opening's outline from the image where the opening is darker than its rim.

    Depth outlines are ragged where stereo drops pixels along edges; the colour image has
    no such dropouts and a hole is dark against its plate. The threshold is halfway
    between the rim's median and the dark core of the opening; the result is the dark
    pixels within ``reach_px`` of the depth mask, connected to it, holes filled.

    Args:
        gray: (H, W) intensity crop.
        mask: (H, W) depth mask of the opening on the same crop.
        ring: (H, W) rim pixels around it (the plate).
        min_contrast: Least rim-to-core intensity difference to trust the image.
        reach_px: How far the outline may move out of the depth mask.

    Returns:
        The refined mask, or None when the contrast is too low or nothing dark is found.
    """
    if not ring.any() or not mask.any():
        return None
    rim = float(np.median(gray[ring]))
    core = float(np.percentile(gray[mask], 25))
    if rim - core < min_contrast:
        return None
    dark = (gray < (rim + core) / 2.0) & dilate_mask(mask, reach_px)
    _, labels = cv2.connectedComponents(dark.astype(np.uint8), connectivity=8)
    touched = np.unique(labels[dark & mask])
    touched = touched[touched > 0]
    if len(touched) == 0:
        return None
    return fill_holes(np.isin(labels, touched))


def convex_hull_mask(mask: Mask) -> Mask:
    """The pixels inside the convex hull of a mask (the mask included)."""
    if not mask.any():
        return mask.copy()
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    hull = cv2.convexHull(np.concatenate(contours))
    out = np.zeros(mask.shape, np.uint8)
    cv2.fillPoly(out, [hull], 1)
    return out.astype(bool) | mask
