"""Back-projection, plane fitting and mask morphology on synthetic arrays."""

from __future__ import annotations

import numpy as np
import pytest

from bt_insert.cell import CameraIntrinsics
from bt_insert.errors import InputError
from bt_insert.geometry import invert, look_at, transform_points
from bt_insert.perception.backprojection import (
    BoundingBox,
    backproject_mask,
    mask_bbox,
    project_points,
)
from bt_insert.perception.masks import close_mask, enclosed_pixels, fill_holes, ring_around
from bt_insert.perception.planes import fit_plane, least_squares_plane

INTRINSICS = CameraIntrinsics(width=80, height=60, fx=100.0, fy=110.0, cx=39.5, cy=29.5)


def test_backproject_mask_round_trips_through_projection() -> None:
    rng = np.random.default_rng(1)
    depth = rng.integers(300, 700, size=(60, 80)).astype(np.uint16)
    depth[10, 12] = 0
    mask = np.zeros((60, 80), bool)
    mask[8:20, 10:30] = True
    T = look_at([10.0, 20.0, 600.0], [0.0, 0.0, 0.0])
    points = backproject_mask(depth, mask, INTRINSICS, T)
    assert points.region_pixels == 12 * 20
    assert len(points.uv) == 12 * 20 - 1, "the zero-depth pixel is dropped"
    assert points.valid_fraction == pytest.approx((240 - 1) / 240)
    uv = project_points(transform_points(invert(T), points.world), INTRINSICS)
    np.testing.assert_allclose(uv, points.uv, atol=1e-9)
    np.testing.assert_allclose(
        points.camera[:, 2], depth[points.uv[:, 1].astype(int), points.uv[:, 0].astype(int)]
    )


def test_backproject_mask_rejects_mismatch_and_empty() -> None:
    depth = np.ones((60, 80), np.uint16)
    T = np.eye(4)
    with pytest.raises(InputError, match="differs"):
        backproject_mask(depth, np.ones((10, 10), bool), INTRINSICS, T)
    with pytest.raises(InputError, match="empty"):
        backproject_mask(depth, np.zeros((60, 80), bool), INTRINSICS, T)


def test_project_points_rejects_points_behind() -> None:
    with pytest.raises(InputError, match="behind"):
        project_points(np.array([[0.0, 0.0, -1.0]]), INTRINSICS)


def test_mask_bbox_and_growth() -> None:
    mask = np.zeros((60, 80), bool)
    mask[5:9, 70:80] = True
    box = mask_bbox(mask)
    assert box == BoundingBox(70, 5, 80, 9)
    assert box.grown(3, 80, 60) == BoundingBox(67, 2, 80, 12)


def test_fit_plane_ignores_outliers_and_refines() -> None:
    rng = np.random.default_rng(2)
    xy = rng.uniform(-50, 50, size=(400, 2))
    normal = np.array([0.1, -0.05, 1.0])
    normal /= np.linalg.norm(normal)
    z = (70.0 - normal[0] * xy[:, 0] - normal[1] * xy[:, 1]) / normal[2]
    points = np.column_stack([xy, z + rng.normal(scale=0.05, size=400)])
    points[:80, 2] -= 9.0  # a hole floor
    plane, inliers = fit_plane(points, 0.5)
    assert set(inliers.tolist()).isdisjoint(range(80))
    assert len(inliers) >= 310
    assert abs(plane.facing(np.array([0, 0, 1.0])).normal @ normal) == pytest.approx(1.0, abs=1e-4)
    assert abs(plane.signed_distance(np.array([0.0, 0.0, 70.0 / normal[2]]))) < 0.05


def test_plane_needs_three_points() -> None:
    with pytest.raises(InputError, match="at least 3"):
        least_squares_plane(np.zeros((2, 3)))
    with pytest.raises(InputError, match="at least 3"):
        fit_plane(np.zeros((2, 3)), 1.0)


def test_enclosed_and_fill_and_ring() -> None:
    surface = np.ones((20, 20), bool)
    surface[5:9, 5:9] = False  # enclosed hole
    surface[0:3, 14:17] = False  # notch open to the border
    enclosed = enclosed_pixels(surface)
    assert enclosed.sum() == 16 and enclosed[5:9, 5:9].all()
    ring_shape = np.zeros((20, 20), bool)
    ring_shape[4:12, 4:12] = True
    ring_shape[6:10, 6:10] = False
    filled = fill_holes(ring_shape)
    assert filled[4:12, 4:12].all() and filled.sum() == 64
    ring = ring_around(filled, 1, 2)
    assert not (ring & filled).any()
    assert not ring[3, 6] and ring[2, 6] and ring[1, 6] and not ring[0, 6]


def test_close_mask_bridges_small_gaps_only() -> None:
    mask = np.zeros((20, 40), bool)
    mask[5:15, 2:10] = True
    mask[5:15, 12:20] = True  # 2 px gap
    mask[5:15, 28:36] = True  # 8 px gap
    closed = close_mask(mask, 2)
    assert closed[10, 10:12].all()
    assert not closed[10, 22:26].any()
