"""Plane fitting: robust to a hole floor, and repeatable under a seed."""

from __future__ import annotations

import numpy as np
import pytest

from bt_insert.errors import InputError
from bt_insert.perception.planes import fit_plane


def test_fit_plane_is_repeatable_and_ignores_the_hole_floor() -> None:
    rng = np.random.default_rng(0)
    points = np.c_[rng.uniform(-50, 50, (5000, 2)), rng.normal(0, 0.5, 5000)]
    points[:800, 2] -= 8.0  # a hole floor below the plate
    fits = {
        (tuple(plane.normal), plane.offset, len(inliers))
        for plane, inliers in (fit_plane(points, 1.0, seed=3) for _ in range(30))
    }
    assert len(fits) == 1
    plane, inliers = fit_plane(points, 1.0, seed=3)
    assert abs(plane.normal[2]) > 0.9999 and abs(plane.offset) < 0.1
    assert not np.isin(np.arange(800), inliers).any()  # the floor points are outliers


def test_fit_plane_rejects_too_few_or_collinear_points() -> None:
    with pytest.raises(InputError, match="at least 3 points"):
        fit_plane(np.zeros((2, 3)), 1.0)
    line = np.c_[np.arange(10.0), np.zeros(10), np.zeros(10)]
    with pytest.raises(InputError, match="collinear"):
        fit_plane(line, 1.0)
