"""Plane fitting: open3d RANSAC for robustness, then least squares on the inliers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from bt_insert.errors import InputError

FloatArray = NDArray[np.float64]

_REFINE_ROUNDS = 20


@dataclass(frozen=True)
class Plane:
    """The plane ``normal . p + offset = 0``.

    Attributes:
        normal: (3,) unit normal.
        offset: Signed offset in mm.
    """

    normal: FloatArray
    offset: float

    def signed_distance(self, points: FloatArray) -> FloatArray:
        """Distances of (N, 3) points along the normal (positive on the normal's side)."""
        return np.asarray(points, dtype=float) @ self.normal + self.offset

    def facing(self, direction: FloatArray) -> Plane:
        """The same plane with its normal turned to have a positive dot with ``direction``."""
        if float(self.normal @ np.asarray(direction, dtype=float)) >= 0.0:
            return self
        return Plane(-self.normal, -self.offset)

    def point(self) -> FloatArray:
        """The point of the plane closest to the origin."""
        return -self.offset * self.normal


def least_squares_plane(points: FloatArray) -> Plane:
    """Total-least-squares plane through points (smallest singular vector).

    Args:
        points: (N, 3) points, N >= 3.

    Returns:
        The plane.

    Raises:
        InputError: If fewer than 3 points are given.
    """
    P = np.asarray(points, dtype=float)
    if len(P) < 3:
        raise InputError(f"a plane needs at least 3 points, got {len(P)}")
    centre = P.mean(axis=0)
    _, _, vt = np.linalg.svd(P - centre, full_matrices=False)
    normal = vt[-1] / np.linalg.norm(vt[-1])
    return Plane(normal, -float(normal @ centre))


def fit_plane(
    points: FloatArray,
    distance_mm: float,
    iterations: int = 200,
    seed: int = 0,
) -> tuple[Plane, NDArray[np.intp]]:
    """Robust plane: open3d ``segment_plane`` (RANSAC), refined on its inliers.

    Args:
        points: (N, 3) points in mm, N >= 3.
        distance_mm: RANSAC inlier distance.
        iterations: RANSAC iterations.
        seed: Seed of open3d's random generator, for repeatable fits.

    Returns:
        The refined plane and the indices of the points within ``distance_mm`` of it.

    Raises:
        InputError: If fewer than 3 points are given.
    """
    P = np.asarray(points, dtype=float)
    if len(P) < 3:
        raise InputError(f"a plane needs at least 3 points, got {len(P)}")
    o3d.utility.random.seed(seed)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P))
    _, inliers = cloud.segment_plane(distance_mm, 3, iterations)
    indices = np.asarray(inliers, dtype=np.intp)
    plane = least_squares_plane(P[indices])
    # open3d's seeded RANSAC is not repeatable (its inlier sets vary between calls); refining
    # to a fixed point of "inliers -> least squares" makes the result depend only on the
    # basin RANSAC lands in, so repeated runs give the same plane.
    for _ in range(_REFINE_ROUNDS):
        refined = np.flatnonzero(np.abs(plane.signed_distance(P)) <= distance_mm)
        if len(refined) < 3 or np.array_equal(refined, indices):
            break
        indices = refined
        plane = least_squares_plane(P[indices])
    return plane, indices
