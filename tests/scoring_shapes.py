"""Synthetic connector views for the scoring tests: polygons drawn at a known scale.

A hole is an outline (the opening in a plate) with optional solid features inside (a
tongue, a pin). Its mating peg has material where the hole is free and a recess where the
hole is solid. The peg is seen from below; like perception's peg views, the view is
mirrored back left-right by default so it shows the peg as seen from above.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from bt_insert.views import View, ViewPair

PLATE_DEPTH_MM = 150.0
FLOOR_DEPTH_MM = 165.0
TONGUE_DEPTH_MM = 151.5
TIP_DEPTH_MM = 100.0
RECESS_DEPTH_MM = 108.0


def _rect(x0: float, y0: float, x1: float, y1: float) -> NDArray[np.float64]:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _circle(diameter: float, segments: int = 48) -> NDArray[np.float64]:
    t = np.linspace(0.0, 2.0 * math.pi, segments, endpoint=False)
    return np.stack([0.5 * diameter * np.cos(t), 0.5 * diameter * np.sin(t)], axis=1)


def _stadium(width: float, height: float, segments: int = 24) -> NDArray[np.float64]:
    r = height / 2.0
    right = np.linspace(-math.pi / 2, math.pi / 2, segments)
    left = np.linspace(math.pi / 2, 3 * math.pi / 2, segments)
    pts = [(width / 2 - r + r * math.cos(a), r * math.sin(a)) for a in right]
    pts += [(-width / 2 + r + r * math.cos(a), r * math.sin(a)) for a in left]
    return np.array(pts, dtype=float)


# name -> (outline, solid features inside the outline); mm, x right, y down on screen.
CONNECTORS: dict[str, tuple[NDArray[np.float64], list[NDArray[np.float64]]]] = {
    "hdmi": (
        np.array(
            [
                [-7.0, -2.275],
                [7.0, -2.275],
                [7.0, 0.725],
                [5.0, 2.275],
                [-5.0, 2.275],
                [-7.0, 0.725],
            ]
        ),
        [],
    ),
    "usb_a": (_rect(-6.25, -2.85, 6.25, 2.85), [_rect(-5.6, -2.0, 5.6, 0.0)]),
    "usb_c": (_stadium(8.34, 2.56), []),
    "rj45": (
        np.array(
            [[-6, -3.4], [6, -3.4], [6, 3.4], [2, 3.4], [2, 4.9], [-2, 4.9], [-2, 3.4], [-6, 3.4]],
            dtype=float,
        ),
        [],
    ),
    "dc": (_circle(6.3), [_circle(2.0)]),
    "notched": (
        np.array(
            [[-3.0, -4.0], [6.0, -4.0], [6.0, 4.0], [-6.0, 4.0], [-6.0, -1.0], [-3.0, -1.0]],
            dtype=float,
        ),
        [],
    ),
}


def _to_pixels(
    poly: NDArray[np.float64],
    angle_deg: float,
    mirror: bool,
    mm_per_px: float,
    centre_px: tuple[float, float],
) -> NDArray[np.int32]:
    a = math.radians(angle_deg)
    # Counter-clockwise on screen (y down) is a negative mathematical angle.
    c, s = math.cos(a), math.sin(a)
    x = c * poly[:, 0] + s * poly[:, 1]
    y = -s * poly[:, 0] + c * poly[:, 1]
    if mirror:
        x = -x
    u = centre_px[0] + x / mm_per_px
    v = centre_px[1] + y / mm_per_px
    return np.round(np.stack([u, v], axis=1) * 16).astype(np.int32)


def _fill(canvas: NDArray, poly_px: NDArray[np.int32], value: float | tuple[int, int, int]) -> None:
    cv2.fillPoly(canvas, [poly_px], value, lineType=cv2.LINE_8, shift=4)


def hole_view(
    name: str,
    *,
    angle_deg: float = 0.0,
    mm_per_px: float = 0.1,
    size_px: int = 200,
    offset_mm: tuple[float, float] = (0.0, 0.0),
    with_depth: bool = True,
    with_scale: bool = True,
    neighbour: str | None = None,
) -> View:
    """Top-down view of a hole opening in a plate.

    Args:
        name: Key of :data:`CONNECTORS`.
        angle_deg: Rotation of the hole, counter-clockwise on screen.
        mm_per_px: Scale.
        size_px: Side of the square crop.
        offset_mm: Shift of the hole from the crop centre.
        with_depth: Include a depth crop.
        with_scale: Set ``mm_per_px`` on the view.
        neighbour: Another connector drawn partly inside the crop at the right border.

    Returns:
        The view.
    """
    centre = (size_px / 2 + offset_mm[0] / mm_per_px, size_px / 2 + offset_mm[1] / mm_per_px)
    image = np.full((size_px, size_px, 3), 180, np.uint8)
    depth = np.full((size_px, size_px), PLATE_DEPTH_MM, np.float32)
    shapes = [(name, centre)]
    if neighbour is not None:
        shapes.append((neighbour, (size_px * 1.12, size_px / 2)))
    for shape, at in shapes:
        outline, solids = CONNECTORS[shape]
        _fill(image, _to_pixels(outline, angle_deg, False, mm_per_px, at), (40, 40, 40))
        _fill(depth, _to_pixels(outline, angle_deg, False, mm_per_px, at), FLOOR_DEPTH_MM)
        for solid in solids:
            _fill(image, _to_pixels(solid, angle_deg, False, mm_per_px, at), (120, 120, 120))
            _fill(depth, _to_pixels(solid, angle_deg, False, mm_per_px, at), TONGUE_DEPTH_MM)
    return View(
        image=image,
        kind="cross",
        mm_per_px=mm_per_px if with_scale else None,
        depth_mm=depth if with_depth else None,
    )


def peg_view(
    name: str,
    *,
    angle_deg: float = 0.0,
    mm_per_px: float = 0.12,
    size_px: int = 200,
    with_depth: bool = True,
    with_scale: bool = True,
    as_seen_from_below: bool = False,
) -> View:
    """View from below of the peg that mates with hole ``name``.

    Args:
        name: Key of :data:`CONNECTORS`.
        angle_deg: Yaw of the peg relative to the hole frame, counter-clockwise on screen
            as seen from above.
        mm_per_px: Scale at the tip.
        size_px: Side of the square crop.
        with_depth: Include a depth crop.
        with_scale: Set ``mm_per_px`` on the view.
        as_seen_from_below: Keep the camera's mirror image instead of un-mirroring it.

    Returns:
        The view; depth is the distance from the camera below the tip.
    """
    centre = (size_px / 2, size_px / 2)
    image = np.full((size_px, size_px, 3), 30, np.uint8)
    depth = np.zeros((size_px, size_px), np.float32)
    outline, solids = CONNECTORS[name]
    _fill(
        image,
        _to_pixels(outline, angle_deg, as_seen_from_below, mm_per_px, centre),
        (200, 200, 200),
    )
    _fill(
        depth, _to_pixels(outline, angle_deg, as_seen_from_below, mm_per_px, centre), TIP_DEPTH_MM
    )
    for solid in solids:
        _fill(
            image, _to_pixels(solid, angle_deg, as_seen_from_below, mm_per_px, centre), (90, 90, 90)
        )
        _fill(
            depth,
            _to_pixels(solid, angle_deg, as_seen_from_below, mm_per_px, centre),
            RECESS_DEPTH_MM,
        )
    return View(
        image=image,
        kind="cross",
        mm_per_px=mm_per_px if with_scale else None,
        depth_mm=depth if with_depth else None,
    )


def angled_view(seed: int, size_px: int = 64) -> View:
    """A stand-in angled view: seeded noise (the geometric scorer ignores it)."""
    rng = np.random.default_rng(seed)
    return View(image=rng.integers(0, 256, (size_px, size_px, 3), dtype=np.uint8), kind="angled")


def pair(cross: View, seed: int = 0) -> ViewPair:
    """Wraps a cross view with a seeded angled view."""
    return ViewPair(cross=cross, angled=angled_view(seed))


def rotated(view: View, quarter_turns: int) -> View:
    """The view rotated by ``quarter_turns`` x 90 degrees counter-clockwise on screen."""
    depth = (
        None
        if view.depth_mm is None
        else np.ascontiguousarray(np.rot90(view.depth_mm, quarter_turns))
    )
    mask = None if view.mask is None else np.ascontiguousarray(np.rot90(view.mask, quarter_turns))
    return View(
        image=np.ascontiguousarray(np.rot90(view.image, quarter_turns)),
        kind=view.kind,
        mm_per_px=view.mm_per_px,
        depth_mm=depth,
        mask=mask,
    )
