"""Yaw canonicalisation: rectangle angle, canonical crop, rotations, image-to-world yaw."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from bt_insert.cell import CameraIntrinsics
from bt_insert.errors import InputError
from bt_insert.geometry import (
    angle_difference,
    invert,
    look_at,
    make_transform,
    rot_z,
    transform_points,
)
from bt_insert.perception import yaw as yaw_module
from bt_insert.perception.backprojection import project_points
from bt_insert.perception.yaw import (
    ROTATIONS_DEG,
    canonical_crop,
    direction_px,
    four_rotations,
    image_angle_of,
    image_angle_to_world_yaw,
    min_area_rect_theta,
    rect_extent_px,
)
from bt_insert.views import View


def rectangle_mask(
    theta_deg: float, length: float = 60.0, width: float = 20.0, size: int = 160
) -> np.ndarray:
    """A filled rectangle whose long side lies at ``theta_deg`` (CCW on screen)."""
    u = direction_px(theta_deg)
    v = direction_px(theta_deg + 90.0)
    c = np.array([size / 2.0, size / 2.0])
    corners = np.array(
        [
            c + sa * length / 2 * u + sb * width / 2 * v
            for sa, sb in ((1, 1), (-1, 1), (-1, -1), (1, -1))
        ]
    )
    mask = np.zeros((size, size), np.uint8)
    cv2.fillPoly(mask, [np.round(corners * 16).astype(np.int32)], 1, shift=4)
    return mask.astype(bool)


def other_convention(rect: tuple) -> tuple:
    """The same box as OpenCV 4.5.1-4.12 would report it when 5.x gives [-90, 0), and back."""
    (cx, cy), (w, h), angle = rect
    if angle <= 0.0:
        return (cx, cy), (h, w), angle + 90.0 if angle > -90.0 else 90.0
    return (cx, cy), (h, w), angle - 90.0


@pytest.mark.parametrize("theta", [0.0, 7.5, 30.0, 45.0, 61.0, 89.0, 100.0, 135.0, 172.0])
def test_min_area_rect_theta_recovers_angle_modulo_90(theta: float) -> None:
    measured = min_area_rect_theta(rectangle_mask(theta))
    assert 0.0 <= measured < 90.0
    error = (measured - theta + 45.0) % 90.0 - 45.0
    assert abs(error) < 1.0


@pytest.mark.parametrize("theta", [0.0, 12.0, 45.0, 77.0])
def test_min_area_rect_theta_same_on_both_opencv_conventions(
    theta: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    mask = rectangle_mask(theta)
    native = min_area_rect_theta(mask)
    real = cv2.minAreaRect
    seen: list[float] = []

    def converted(points: np.ndarray) -> tuple:
        rect = other_convention(real(points))
        seen.append(rect[2])
        return rect

    monkeypatch.setattr(yaw_module.cv2, "minAreaRect", converted)
    assert min_area_rect_theta(mask) == pytest.approx(native, abs=1e-6)
    # The patched call really returned the other convention's angle range.
    native_angle = real(yaw_module.mask_contour_points(mask).astype(np.float32))[2]
    assert (seen[0] > 0) != (native_angle > 0)


def test_min_area_rect_theta_counter_clockwise_on_screen() -> None:
    # A bar rising to the right on screen (towards smaller rows) is at +20 degrees.
    mask = rectangle_mask(20.0)
    rows, cols = np.nonzero(mask)
    right = cols > np.median(cols) + 15
    assert rows[right].mean() < np.median(rows)
    assert min_area_rect_theta(mask) == pytest.approx(20.0, abs=1.0)


def test_min_area_rect_theta_rejects_empty_mask() -> None:
    with pytest.raises(InputError, match="empty"):
        min_area_rect_theta(np.zeros((10, 10), bool))


def test_rect_extent_follows_theta() -> None:
    along, across = rect_extent_px(rectangle_mask(30.0), 30.0)
    assert along == pytest.approx(61.0, abs=2.0)
    assert across == pytest.approx(21.0, abs=2.0)
    along, across = rect_extent_px(rectangle_mask(30.0), 120.0)
    assert (along, across) == pytest.approx((21.0, 61.0), abs=2.0)


@pytest.mark.parametrize("theta", [0.0, 25.0, 60.0, 89.0])
def test_canonical_crop_axis_aligns_mask_and_keeps_corners(theta: float) -> None:
    mask = rectangle_mask(theta, length=100.0, width=30.0, size=200)
    crop = canonical_crop(mask, (100.0, 100.0), theta, 150)
    assert crop.dtype == bool and crop.shape == (150, 150)
    rows, cols = np.nonzero(crop)
    assert np.ptp(cols) + 1 == pytest.approx(100, abs=3)
    assert np.ptp(rows) + 1 == pytest.approx(30, abs=3)
    # The whole rectangle survives the rotation: no corner is cut.
    assert crop.sum() == pytest.approx(mask.sum(), rel=0.03)
    assert min_area_rect_theta(crop) in (pytest.approx(0.0, abs=1.0), pytest.approx(89.5, abs=1.0))


def test_canonical_crop_interpolation_per_type() -> None:
    depth = np.zeros((50, 50), np.uint16)
    depth[:, 25:] = 500  # an edge between missing and valid depth
    out = canonical_crop(depth, (25.0, 25.0), 33.0, 50)
    assert out.dtype == np.uint16
    assert set(np.unique(out)) <= {0, 500}, "depth must not be blended across an edge"
    rgb = np.zeros((50, 50, 3), np.uint8)
    rgb[:, 25:] = 200
    out_rgb = canonical_crop(rgb, (25.0, 25.0), 33.0, 50)
    assert out_rgb.shape == (50, 50, 3) and len(np.unique(out_rgb)) > 2


def test_canonical_crop_rejects_bad_size() -> None:
    with pytest.raises(InputError, match="size_px"):
        canonical_crop(np.zeros((5, 5), np.uint8), (2.0, 2.0), 0.0, 0)


def test_four_rotations_turn_image_depth_and_mask_together() -> None:
    image = np.zeros((40, 40, 3), np.uint8)
    image[5, 30] = 255  # a marker up and to the right of the centre, at +~50 degrees
    depth = image[:, :, 0].astype(np.float32)
    view = View(image=image, kind="cross", mm_per_px=0.2, depth_mm=depth, mask=image[:, :, 0] > 0)
    views = four_rotations(view)
    assert len(views) == len(ROTATIONS_DEG) == 4
    centre = np.array([19.5, 19.5])
    marker_angle = image_angle_of(np.array([30.0, 5.0]) - centre)
    for rotation, turned in zip(ROTATIONS_DEG, views, strict=True):
        ys, xs = np.nonzero(turned.image[:, :, 0])
        assert turned.depth_mm is not None and turned.mask is not None
        assert np.array_equal(np.nonzero(turned.depth_mm), (ys, xs))
        assert np.array_equal(np.nonzero(turned.mask), (ys, xs))
        angle = image_angle_of(np.array([xs[0], ys[0]], float) - centre)
        # The view's +x axis is the input direction at +rotation: content turns clockwise.
        assert angle_difference(math.radians(angle), math.radians(marker_angle - rotation)) == (
            pytest.approx(0.0, abs=1e-9)
        )
        assert turned.mm_per_px == 0.2 and turned.kind == "cross"


INTRINSICS = CameraIntrinsics(width=640, height=480, fx=600.0, fy=600.0, cx=319.5, cy=239.5)


def projected_angle(
    T_world_camera: np.ndarray, point: np.ndarray, yaw: float
) -> tuple[float, tuple]:
    """Image angle and pixel of a world direction at ``yaw`` starting at ``point``."""
    ends = np.array([point, point + 5.0 * np.array([math.cos(yaw), math.sin(yaw), 0.0])])
    uv = project_points(transform_points(invert(T_world_camera), ends), INTRINSICS)
    return image_angle_of(uv[1] - uv[0]), (float(uv[0, 0]), float(uv[0, 1]))


def test_top_down_camera_image_angle_equals_world_yaw() -> None:
    T = look_at([0.0, 0.0, 500.0], [0.0, 0.0, 0.0], up_hint=(0.0, 1.0, 0.0))
    for phi in (0.0, 30.0, 90.0, 150.0, -60.0):
        yaw = image_angle_to_world_yaw(phi, T, (319.5, 239.5), INTRINSICS, 0.0)
        assert angle_difference(yaw, math.radians(phi)) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("camera_roll_deg", [0.0, 90.0, -35.0, 180.0])
def test_world_yaw_through_camera_rotated_about_optical_axis(camera_roll_deg: float) -> None:
    T = look_at([20.0, -10.0, 500.0], [20.0, -10.0, 0.0]) @ make_transform(
        rot_z(math.radians(camera_roll_deg))
    )
    hole = np.array([35.0, 5.0, 60.0])
    for yaw in (0.0, 0.4, 1.2, -2.0):
        phi, px = projected_angle(T, hole, yaw)
        result = image_angle_to_world_yaw(phi, T, px, INTRINSICS, float(hole[2]))
        assert angle_difference(result, yaw) == pytest.approx(0.0, abs=1e-6)
        # Rolling the camera by r about its (downward) optical axis turns the world by -r
        # under it, so on screen every direction appears turned counter-clockwise by r.
        expected = math.radians(math.degrees(yaw) + camera_roll_deg)
        assert angle_difference(math.radians(phi), expected) == pytest.approx(0.0, abs=1e-6)


def test_world_yaw_through_tilted_camera_differs_from_adding_angles() -> None:
    T = look_at([0.0, -300.0, 450.0], [0.0, 0.0, 0.0], up_hint=(0.0, 1.0, 0.0)) @ make_transform(
        rot_z(0.3)
    )
    hole = np.array([30.0, 20.0, 0.0])
    worst_naive = 0.0
    for yaw in np.linspace(-3.0, 3.0, 13):
        phi, px = projected_angle(T, hole, float(yaw))
        result = image_angle_to_world_yaw(phi, T, px, INTRINSICS, 0.0)
        assert angle_difference(result, float(yaw)) == pytest.approx(0.0, abs=1e-6)
        worst_naive = max(worst_naive, abs(angle_difference(math.radians(phi) - 0.3, float(yaw))))
    assert worst_naive > math.radians(5.0), "a tilted camera foreshortens angles"


def test_world_yaw_rejects_plane_behind_camera() -> None:
    T = look_at([0.0, 0.0, 500.0], [0.0, 0.0, 0.0])
    with pytest.raises(InputError, match="behind"):
        image_angle_to_world_yaw(0.0, T, (319.5, 239.5), INTRINSICS, 900.0)
