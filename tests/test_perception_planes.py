"""Plane fitting: repeatable results on top of open3d's RANSAC."""

from __future__ import annotations

import numpy as np

from bt_insert.perception.planes import fit_plane


def test_fit_plane_is_repeatable_despite_open3d_ransac() -> None:
    rng = np.random.default_rng(0)
    points = np.c_[rng.uniform(-50, 50, (5000, 2)), rng.normal(0, 0.5, 5000)]
    points[:800, 2] -= 8.0  # a hole floor below the plate
    fits = {
        (tuple(plane.normal), plane.offset, len(inliers))
        for plane, inliers in (fit_plane(points, 1.0, seed=3) for _ in range(30))
    }
    assert len(fits) == 1
