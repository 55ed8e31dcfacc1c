"""Yaw canonicalisation: the hole's in-plane angle, the canonical crop and its rotations.

Sign convention for every image-frame angle in this module (and in
:class:`~bt_insert.perception.localisation.HoleCandidate`): degrees, measured from the
image +x axis (pixel columns, to the right), **counter-clockwise on screen positive**.
Pixel rows grow downwards, so a direction at angle ``phi`` is the pixel vector
``(cos phi, -sin phi)``. For a camera looking straight down with image up = world +y, an
image angle therefore equals the world yaw about +z; :func:`image_angle_to_world_yaw`
handles every other camera pose.

The yaw hypotheses follow the method: ``theta`` in [0, 90) from the minimum-area rectangle,
the canonical crop whose +x axis is the image direction at ``theta``, and four views whose
+x axes are the image directions ``phi = theta + rotation`` for rotation 0, 90, 180, 270.
"""

from __future__ import annotations

import math
from typing import Any, TypeVar

import cv2
import numpy as np
from numpy.typing import NDArray

from bt_insert.cell import CameraIntrinsics
from bt_insert.errors import InputError
from bt_insert.perception.backprojection import pixel_rays
from bt_insert.views import View

ROTATIONS_DEG = (0, 90, 180, 270)
"""Rotations of the canonical view, in the order :func:`four_rotations` returns them."""

_DIRECTION_PROBE_PX = 20.0
_MIN_ELONGATION = 1.5
"""Second-moment eigenvalue ratio above which a mask has a principal axis."""
_REFINE_AGREEMENT_DEG = 15.0

ScalarT = TypeVar("ScalarT", bound=np.generic)


def mask_contour_points(mask: NDArray[np.bool_]) -> NDArray[np.int32]:
    """Boundary pixels of every region of a mask, stacked.

    Args:
        mask: (H, W) bool mask.

    Returns:
        (N, 2) int32 pixel coordinates (x, y).

    Raises:
        InputError: If the mask is not 2-D or has no pixel set.
    """
    if mask.ndim != 2:
        raise InputError(f"mask must be 2-D, got shape {mask.shape}")
    if not np.any(mask):
        raise InputError("mask is empty: no pixel set")
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return np.concatenate([c.reshape(-1, 2) for c in contours]).astype(np.int32)


def min_area_rect_theta(mask: NDArray[np.bool_]) -> float:
    """Angle of the mask's minimum-area rectangle, in [0, 90) degrees, CCW on screen.

    The rectangle's angle is combined with the principal axis and an edge fit when the
    mask is elongated (see the body).

    OpenCV has reported the rectangle angle in [-90, 0) (before 4.5.1 and from 4.13),
    and in (0, 90] (4.5.1 to 4.12), always measured from +x towards +y in pixel
    coordinates, i.e. clockwise on screen. A rectangle's sides are 90 degrees apart, so
    ``(-angle) % 90`` names the same side set on every version.

    Args:
        mask: (H, W) bool mask of one opening.

    Returns:
        theta in degrees, 0 <= theta < 90.

    Raises:
        InputError: If the mask is empty or not 2-D.
    """
    points = mask_contour_points(mask).astype(np.float32)
    _, _, angle = cv2.minAreaRect(points)
    theta = (-float(angle)) % 90.0
    theta = 0.0 if theta >= 90.0 - 1e-9 else theta
    # Each estimate has its own pixel bias: the rectangle of a staircase snaps to the grid
    # (a 26 x 9 px bar at 3 degrees can come out at 0) and is thrown off by rounded ends,
    # the principal axis leans with a partly filled edge row, the edge fit with a notch.
    # For an elongated opening (every connector here) the median of the three is kept;
    # square or irregular shapes, where the other two are undefined, keep the rectangle.
    axis = principal_axis_theta(mask)
    if axis is not None and abs(_difference_mod_90(axis, theta)) <= _REFINE_AGREEMENT_DEG:
        boundary = mask_contour_points(mask).astype(np.float64)
        estimates = [axis, edge_fit_theta(boundary, axis)]
        offsets = [0.0, *(_difference_mod_90(e, theta) for e in estimates)]
        theta = (theta + float(np.median(offsets))) % 90.0
    return 0.0 if theta >= 90.0 - 1e-9 else theta


def edge_fit_theta(points: NDArray[np.float64], theta_deg: float) -> float:
    """Sub-pixel angle of the long sides of a rectangle-like outline near ``theta_deg``.

    The boundary points of the two sides parallel to the longer axis (within a pixel of
    the extremes across it, away from the corners) are fitted with one common slope.

    Args:
        points: (N, 2) boundary pixel coordinates.
        theta_deg: Approximate angle of one side set, degrees CCW on screen.

    Returns:
        The refined angle in [0, 90), or ``theta_deg % 90`` when the sides are too short.
    """
    best: tuple[float, float] | None = None
    for axis_deg in (theta_deg, theta_deg + 90.0):
        along = points @ direction_px(axis_deg)
        across = points @ direction_px(axis_deg + 90.0)
        middle = (along > along.min() + 1.5) & (along < along.max() - 1.5)
        numerator = denominator = 0.0
        for side in (
            middle & (across <= across.min() + 1.0),
            middle & (across >= across.max() - 1.0),
        ):
            if np.count_nonzero(side) < 3:
                continue
            a, b = along[side] - along[side].mean(), across[side] - across[side].mean()
            numerator += float(a @ b)
            denominator += float(a @ a)
        length = float(np.ptp(along))
        if denominator > 0 and (best is None or length > best[1]):
            # ``across`` grows towards axis + 90, so a positive slope turns the side CCW.
            best = (axis_deg + math.degrees(math.atan(numerator / denominator)), length)
    return (theta_deg if best is None else best[0]) % 90.0


def _difference_mod_90(a: float, b: float) -> float:
    return (a - b + 45.0) % 90.0 - 45.0


def principal_axis_theta(mask: NDArray[np.bool_]) -> float | None:
    """Angle of a mask's principal (second-moment) axis, in [0, 90) degrees CCW on screen.

    Args:
        mask: (H, W) bool mask.

    Returns:
        theta, or None when the mask is not elongated enough for the axis to be defined
        (eigenvalue ratio below :data:`_MIN_ELONGATION`).
    """
    m = cv2.moments(mask.astype(np.uint8), binaryImage=True)
    a, b, c = m["mu20"], m["mu11"], m["mu02"]
    spread = math.hypot(a - c, 2.0 * b)
    small = (a + c - spread) / 2.0
    large = (a + c + spread) / 2.0
    if small <= 0.0 or large / small < _MIN_ELONGATION:
        return None
    # Axis angle in pixel coordinates (towards +y, clockwise on screen), negated.
    theta = (-math.degrees(0.5 * math.atan2(2.0 * b, a - c))) % 90.0
    return 0.0 if theta >= 90.0 - 1e-9 else theta


def direction_px(phi_deg: float) -> NDArray[np.float64]:
    """Unit pixel vector (dx, dy) of an image angle (CCW on screen, rows grow downwards).

    Args:
        phi_deg: Image angle in degrees.

    Returns:
        The (2,) direction in pixel coordinates.
    """
    phi = math.radians(phi_deg)
    return np.array([math.cos(phi), -math.sin(phi)])


def image_angle_of(vector_px: NDArray[np.float64]) -> float:
    """Image angle (degrees, CCW on screen) of a pixel-coordinate vector.

    Args:
        vector_px: (2,) vector (dx, dy) in pixel coordinates.

    Returns:
        The angle in (-180, 180].
    """
    return math.degrees(math.atan2(-float(vector_px[1]), float(vector_px[0])))


def rect_extent_px(mask: NDArray[np.bool_], theta_deg: float) -> tuple[float, float]:
    """Extent of a mask along the image direction ``theta`` and across it.

    Measured on the mask's boundary pixels (each a unit square), so it does not depend on
    which side OpenCV calls the rectangle's width.

    Args:
        mask: (H, W) bool mask.
        theta_deg: Image angle of the first axis, degrees CCW on screen.

    Returns:
        (extent along theta, extent across) in pixels.

    Raises:
        InputError: If the mask is empty.
    """
    points = mask_contour_points(mask).astype(np.float64)
    u = direction_px(theta_deg)
    v = direction_px(theta_deg + 90.0)
    along, across = points @ u, points @ v
    return float(np.ptp(along) + 1.0), float(np.ptp(across) + 1.0)


def _interpolation_for(array: NDArray[np.generic]) -> int:
    # Depth and masks must not blend across edges (a mix of a hole floor and a missing
    # pixel is no depth at all), so only 8-bit images are interpolated.
    return cv2.INTER_LINEAR if array.dtype == np.uint8 else cv2.INTER_NEAREST


def canonical_crop(
    image: NDArray[ScalarT],
    center_px: tuple[float, float],
    theta_deg: float,
    size_px: int,
) -> NDArray[ScalarT]:
    """Axis-aligned square crop: its +x axis is the image direction at ``theta_deg``.

    The content is turned clockwise on screen by ``theta`` about ``center_px``
    (``getRotationMatrix2D(center, -theta, 1)``, whose positive angle is counter-clockwise
    on screen) and sampled straight into the output canvas, so no corner of the crop is
    cut: pixels outside the source read as 0. 8-bit images use bilinear interpolation;
    depth (uint16/float) and bool masks use nearest neighbour.

    Args:
        image: (H, W, C) or (H, W) array: RGB, depth or a bool mask.
        center_px: Crop centre (x, y) in source pixels.
        theta_deg: Image angle of the hole's canonical x axis, degrees CCW on screen.
        size_px: Side of the square output.

    Returns:
        The (size_px, size_px[, C]) crop with the input's dtype.

    Raises:
        InputError: If ``size_px`` is not positive or the image is empty.
    """
    return similarity_crop(image, center_px, -float(theta_deg), 1.0, size_px)


def similarity_crop(
    image: NDArray[ScalarT],
    center_px: tuple[float, float],
    rotation_deg: float,
    scale: float,
    size_px: int,
) -> NDArray[ScalarT]:
    """Square crop centred on ``center_px``, content turned and scaled about that point.

    Sampling goes straight into the output canvas, so nothing is cut at the corners;
    pixels outside the source read as 0. 8-bit images are interpolated bilinearly, depth
    and bool masks by nearest neighbour.

    Args:
        image: (H, W, C) or (H, W) array.
        center_px: Source point that lands on the crop centre, (x, y).
        rotation_deg: Turn of the content, CCW on screen (``getRotationMatrix2D`` sign).
        scale: Output pixels per source pixel.
        size_px: Side of the square output.

    Returns:
        The (size_px, size_px[, C]) crop with the input's dtype.

    Raises:
        InputError: If ``size_px`` or ``scale`` is not positive or the image is empty.
    """
    if size_px <= 0:
        raise InputError(f"crop: size_px must be positive, got {size_px}")
    if not scale > 0:
        raise InputError(f"crop: scale must be positive, got {scale}")
    if image.size == 0 or image.ndim not in (2, 3):
        raise InputError(f"crop: expected a non-empty 2-D or 3-D image, got shape {image.shape}")
    cx, cy = float(center_px[0]), float(center_px[1])
    M = cv2.getRotationMatrix2D((cx, cy), float(rotation_deg), float(scale))
    half = (size_px - 1) / 2.0
    M[0, 2] += half - cx
    M[1, 2] += half - cy
    is_bool = image.dtype == np.bool_
    source: NDArray[Any] = image.astype(np.uint8) if is_bool else image
    out: NDArray[Any] = cv2.warpAffine(
        source,
        M,
        (size_px, size_px),
        flags=_interpolation_for(image),
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    return out.astype(bool) if is_bool else out


def _rot90(array: NDArray[ScalarT], k: int) -> NDArray[ScalarT]:
    return np.ascontiguousarray(np.rot90(array, k))


def four_rotations(view: View) -> list[View]:
    """The four yaw hypotheses of a canonical view, for rotation 0, 90, 180 and 270.

    The view for ``rotation`` has as +x axis the direction at ``rotation`` (CCW on screen)
    of the input view, so its content appears turned clockwise by ``rotation``; with the
    canonical view of angle ``theta`` it is the hole seen in the frame at image angle
    ``phi = theta + rotation``. Image, depth and mask turn together.

    Args:
        view: Canonical (axis-aligned) view.

    Returns:
        Four views in the order of :data:`ROTATIONS_DEG`.
    """
    out = []
    for rotation in ROTATIONS_DEG:
        k = -rotation // 90  # np.rot90 turns counter-clockwise for positive k
        out.append(
            View(
                image=_rot90(view.image, k),
                kind=view.kind,
                mm_per_px=view.mm_per_px,
                depth_mm=None if view.depth_mm is None else _rot90(view.depth_mm, k),
                mask=None if view.mask is None else _rot90(view.mask, k),
            )
        )
    return out


def pixel_ray_world(
    uv: NDArray[np.float64], T_world_camera: NDArray[np.float64], intrinsics: CameraIntrinsics
) -> NDArray[np.float64]:
    """World directions of the camera rays through pixels.

    Args:
        uv: (N, 2) pixel coordinates.
        T_world_camera: Camera pose.
        intrinsics: Camera intrinsics.

    Returns:
        (N, 3) ray directions in the world (not normalised; camera z component 1).
    """
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    return (
        pixel_rays(uv[:, 0], uv[:, 1], intrinsics)
        @ np.asarray(T_world_camera, dtype=float)[:3, :3].T
    )


def intersect_pixels_with_plane(
    uv: NDArray[np.float64],
    T_world_camera: NDArray[np.float64],
    intrinsics: CameraIntrinsics,
    normal: NDArray[np.float64],
    point: NDArray[np.float64],
) -> NDArray[np.float64]:
    """World points where the rays through pixels meet a plane.

    Args:
        uv: (N, 2) pixel coordinates.
        T_world_camera: Camera pose.
        intrinsics: Camera intrinsics.
        normal: (3,) plane normal in the world.
        point: (3,) a point of the plane in the world.

    Returns:
        (N, 3) world points.

    Raises:
        InputError: If a ray is parallel to the plane or meets it behind the camera.
    """
    origin = np.asarray(T_world_camera, dtype=float)[:3, 3]
    rays = pixel_ray_world(uv, T_world_camera, intrinsics)
    n = np.asarray(normal, dtype=float)
    denom = rays @ n
    if np.any(np.abs(denom) < 1e-9):
        raise InputError("a camera ray is parallel to the plane")
    s = ((np.asarray(point, dtype=float) - origin) @ n) / denom
    if np.any(s <= 0):
        raise InputError("the plane is behind the camera for some pixel")
    return origin + s[:, None] * rays


def image_angle_to_world_yaw(
    phi_deg: float,
    T_world_camera: NDArray[np.float64],
    center_px: tuple[float, float],
    intrinsics: CameraIntrinsics,
    plane_z: float,
) -> float:
    """World yaw of an image-frame direction, through the camera's rotation.

    Two points, the centre and one a few pixels along ``phi``, are back-projected onto the
    horizontal plane ``z = plane_z``; the yaw is the heading of the world segment between
    them. A straight image line is a straight line on the plane, so this is exact for any
    camera pose (rotated about its optical axis, tilted), unlike adding angles.

    Args:
        phi_deg: Image angle in degrees, CCW on screen.
        T_world_camera: Camera pose at capture.
        center_px: (x, y) pixel where the direction starts (the hole centre).
        intrinsics: Camera intrinsics.
        plane_z: World height of the plane holding the direction, mm.

    Returns:
        Yaw in radians in (-pi, pi].

    Raises:
        InputError: If the plane is not in front of the camera at these pixels.
    """
    c = np.asarray(center_px, dtype=float)
    uv = np.vstack([c, c + _DIRECTION_PROBE_PX * direction_px(phi_deg)])
    p = intersect_pixels_with_plane(
        uv, T_world_camera, intrinsics, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, plane_z])
    )
    d = p[1] - p[0]
    yaw = math.atan2(d[1], d[0])
    return math.pi if yaw == -math.pi else yaw
