"""Where a hole is believed to be: a probability grid over the plate, updated from contacts.

Perception gives each hole a position with an error of a few millimetres (hand-eye
calibration, depth, the arm's absolute accuracy). Every insertion attempt then feels
something about it, and the next attempt at the same hole starts from what was felt:

* a spiral that searched a disc without the peg entering makes the disc less likely, by
  the chance that the peg would have entered had the hole been there (it may have had
  the wrong yaw: :meth:`HoleBelief.searched`);
* a peg that entered an opening puts the hole within the opening's capture of that
  point, unless the opening was another one (:meth:`HoleBelief.entered`);
* a pause of the spiral (the peg sank onto a lead-in, or a wall caught it) puts an
  opening's edge near that point (:meth:`HoleBelief.brushed`).

The belief is a grid of log-probabilities over the hole centre's world xy, so these
non-Gaussian updates multiply in exactly; its mean and covariance
(:class:`BeliefEstimate`) aim the next approach and size its spiral. All positions are
of the peg tip's centre, not the tool: the caller moves tool positions by the attempt's
in-hand correction first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bt_insert.errors import InputError
from bt_insert.geometry import FloatArray

Point = tuple[float, float]

_PEAK_RADIUS_MM = 1.0
"""Disc around the mode and the mean whose masses decide where a search starts."""
_PEAK_RATIO = 2.0
"""The mode must hold this many times the mass of the mean and of the point opposite it
to be searched from."""


@dataclass(frozen=True)
class BeliefEstimate:
    """The belief's mean and covariance.

    Attributes:
        mean_xy_mm: Mean hole centre, world mm.
        covariance_mm2: ``(var_x, cov_xy, var_y)``, mm^2.
        mode_xy_mm: Where a search starts: the most probable hole centre when the belief
            peaks there clearly (after an entry: a sharp peak on a broad floor, whose mean
            lies between them), else the mean (after a centred miss: a ring).
        spread_mm: Root mean square distance of the hole centre from that point, mm: the
            radius scale a search from it must cover.
    """

    mean_xy_mm: Point
    covariance_mm2: tuple[float, float, float]
    mode_xy_mm: Point
    spread_mm: float

    def axes(self) -> tuple[float, float, float]:
        """The 1-sigma ellipse: major and minor semi-axes (mm) and the major's angle (rad)."""
        a, b, c = self.covariance_mm2
        values, vectors = np.linalg.eigh(np.array([[a, b], [b, c]]))
        minor, major = (math.sqrt(max(float(v), 0.0)) for v in values)
        angle = math.atan2(float(vectors[1, 1]), float(vectors[0, 1]))
        return major, minor, angle

    def ellipse_xy(self, sigmas: float = 2.0, points: int = 48) -> FloatArray:
        """Points of the belief's ellipse around its mean.

        Args:
            sigmas: Size in sigmas (2: about 86 % of a 2-D Gaussian).
            points: How many points.

        Returns:
            (points, 2) world xy, mm.
        """
        major, minor, angle = self.axes()
        t = np.linspace(0.0, 2.0 * math.pi, points, endpoint=False)
        u = sigmas * major * np.cos(t)
        v = sigmas * minor * np.sin(t)
        c, s = math.cos(angle), math.sin(angle)
        x = self.mean_xy_mm[0] + c * u - s * v
        y = self.mean_xy_mm[1] + s * u + c * v
        return np.stack([x, y], axis=1)

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly values (mm, degrees)."""
        major, minor, angle = self.axes()
        return {
            "mean_xy_mm": [round(v, 4) for v in self.mean_xy_mm],
            "covariance_mm2": [round(v, 5) for v in self.covariance_mm2],
            "mode_xy_mm": [round(v, 4) for v in self.mode_xy_mm],
            "spread_mm": round(self.spread_mm, 4),
            "sigma_major_mm": round(major, 4),
            "sigma_minor_mm": round(minor, 4),
            "major_axis_deg": round(math.degrees(angle), 2),
        }


class HoleBelief:
    """A probability grid over a hole centre's world xy; every update returns a new belief.

    Args:
        x_mm: (N,) cell centres along x.
        y_mm: (M,) cell centres along y.
        log_p: (M, N) unnormalised log-probabilities.
    """

    def __init__(self, x_mm: FloatArray, y_mm: FloatArray, log_p: FloatArray) -> None:
        if log_p.shape != (len(y_mm), len(x_mm)):
            raise InputError(f"belief grid {log_p.shape} does not match {len(y_mm)}x{len(x_mm)}")
        if not np.isfinite(log_p).any():
            raise InputError("belief grid has no finite cell")
        self._x = x_mm
        self._y = y_mm
        self._log_p = log_p - float(np.max(log_p))

    @classmethod
    def gaussian(
        cls,
        mean_xy_mm: Point,
        sigma_mm: float,
        resolution_mm: float,
        extent_sigmas: float = 4.0,
        margin_mm: float = 2.0,
    ) -> HoleBelief:
        """The prior: an isotropic Gaussian around perception's estimate.

        Args:
            mean_xy_mm: Estimated hole centre, world mm.
            sigma_mm: 1-sigma error per axis, mm.
            resolution_mm: Grid cell size, mm.
            extent_sigmas: Half-width of the grid in sigmas.
            margin_mm: Added to the half-width (room for a shifted posterior).

        Returns:
            The belief.

        Raises:
            InputError: If a size is not positive and finite, or the mean is not finite.
        """
        for name, value in (("sigma_mm", sigma_mm), ("resolution_mm", resolution_mm)):
            if not (math.isfinite(value) and value > 0.0):
                raise InputError(f"belief: {name} must be positive, got {value}")
        if not all(math.isfinite(v) for v in mean_xy_mm):
            raise InputError(f"belief: mean must be finite, got {mean_xy_mm}")
        half = extent_sigmas * sigma_mm + margin_mm
        steps = np.arange(-half, half + 0.5 * resolution_mm, resolution_mm)
        x = mean_xy_mm[0] + steps
        y = mean_xy_mm[1] + steps
        dx = x[None, :] - mean_xy_mm[0]
        dy = y[:, None] - mean_xy_mm[1]
        return cls(x, y, -(dx**2 + dy**2) / (2.0 * sigma_mm**2))

    def _squared_distance(self, point_xy: Point) -> FloatArray:
        dx = self._x[None, :] - point_xy[0]
        dy = self._y[:, None] - point_xy[1]
        return np.asarray(dx**2 + dy**2)

    def _times(self, likelihood: FloatArray) -> HoleBelief:
        with np.errstate(divide="ignore"):
            log_p = self._log_p + np.log(likelihood)
        if not np.isfinite(log_p).any():
            # Evidence that rules every cell out contradicts the grid: keep the belief.
            return self
        return HoleBelief(self._x, self._y, log_p)

    def searched(
        self, centre_xy_mm: Point, radius_mm: float, capture_mm: float, detection: float
    ) -> HoleBelief:
        """A search that did not enter: the disc it covered is less likely.

        A spiral whose pitch is within twice the capture range covers the disc out to its
        radius plus the capture; a hole there would have taken the peg with probability
        ``detection`` (less than one: the yaw may have been wrong, the peg may have rested
        on a lead-in).

        Args:
            centre_xy_mm: Where the search was centred (peg position).
            radius_mm: Radius it reached (0 for a descent alone).
            capture_mm: How far off a hole still takes the peg.
            detection: Chance of entering a hole in the covered disc.

        Returns:
            The updated belief.
        """
        reach = max(radius_mm, 0.0) + max(capture_mm, 0.0)
        inside = self._squared_distance(centre_xy_mm) <= reach**2
        detection = min(max(detection, 0.0), 1.0)
        return self._times(np.where(inside, 1.0 - detection, 1.0))

    def entered(
        self, point_xy_mm: Point, sigma_mm: float, confidence: float, search_area_mm2: float
    ) -> HoleBelief:
        """The peg entered an opening here: the hole is within a capture of it.

        The likelihood of entering at the point is a Gaussian of the hole centre about it
        (with probability ``confidence``), or an entry into another opening anywhere in
        the area searched (uniform over it).

        Args:
            point_xy_mm: Where the peg entered (peg position).
            sigma_mm: Spread of the hole centre about that point (the opening's capture).
            confidence: Chance that the opening was this hole, not another one in reach.
            search_area_mm2: Area the attempt searched.

        Returns:
            The updated belief.
        """
        density = np.exp(-self._squared_distance(point_xy_mm) / (2.0 * sigma_mm**2))
        density /= 2.0 * math.pi * sigma_mm**2
        confidence = min(max(confidence, 0.0), 1.0)
        other = (1.0 - confidence) / max(search_area_mm2, 2.0 * math.pi * sigma_mm**2)
        return self._times(other + confidence * density)

    def brushed(self, point_xy_mm: Point, reach_mm: float, weight: float) -> HoleBelief:
        """The spiral paused here (sank onto a lead-in, or a wall caught it).

        The peg overlapped an opening's edge: the centre lies within about ``reach_mm``
        (half the opening plus half the peg) of the point. ``weight`` bounds how much one
        pause says, since another opening or a plate feature can cause it too.

        Args:
            point_xy_mm: Where the pause began (peg position).
            reach_mm: Distance from an edge contact to the opening's centre.
            weight: Share of the likelihood that the pause was at this hole.

        Returns:
            The updated belief.
        """
        near = np.exp(-self._squared_distance(point_xy_mm) / (2.0 * reach_mm**2))
        weight = min(max(weight, 0.0), 1.0)
        return self._times((1.0 - weight) + weight * near)

    def _probabilities(self) -> FloatArray:
        p = np.exp(self._log_p)
        return np.asarray(p / p.sum())

    def estimate(self) -> BeliefEstimate:
        """The belief's mean and covariance."""
        p = self._probabilities()
        px, py = p.sum(axis=0), p.sum(axis=1)
        mx, my = float(px @ self._x), float(py @ self._y)
        dx, dy = self._x - mx, self._y - my
        var_x = float(px @ dx**2)
        var_y = float(py @ dy**2)
        cov = float(dy @ p @ dx)
        row, column = np.unravel_index(int(np.argmax(p)), p.shape)
        mode = (
            _parabolic_peak(self._x, self._log_p[row, :], int(column)),
            _parabolic_peak(self._y, self._log_p[:, column], int(row)),
        )
        aim = mode if self._peaked(p, mode, (mx, my)) else (mx, my)
        spread = math.sqrt(float((p * self._squared_distance(aim)).sum()))
        return BeliefEstimate((mx, my), (var_x, cov, var_y), aim, spread)

    def _peaked(self, p: FloatArray, mode: Point, mean: Point) -> bool:
        # A search from the mode pays only when the mode holds clearly more than the mean
        # does around it, and more than the point opposite it across the mean (an entry's
        # sharp peak, a pause on one side). After a centred miss the belief is a ring:
        # its depleted centre holds less than any point of the ring, but the mode is an
        # arbitrary one of them, as likely as the point opposite, and the search stays on
        # the mean.
        step = float(self._x[1] - self._x[0]) if len(self._x) > 1 else 1.0
        radius = max(_PEAK_RADIUS_MM, 2.0 * step)
        opposite = (2.0 * mean[0] - mode[0], 2.0 * mean[1] - mode[1])
        at_mode = float(p[self._squared_distance(mode) <= radius**2].sum())
        at_mean = float(p[self._squared_distance(mean) <= radius**2].sum())
        at_opposite = float(p[self._squared_distance(opposite) <= radius**2].sum())
        return at_mode > _PEAK_RATIO * max(at_mean, at_opposite)

    def mass_within(self, centre_xy_mm: Point, radius_mm: float) -> float:
        """Probability that the hole centre lies within ``radius_mm`` of a point.

        Args:
            centre_xy_mm: The point.
            radius_mm: The radius.

        Returns:
            The probability, in [0, 1].
        """
        inside = self._squared_distance(centre_xy_mm) <= radius_mm**2
        return float(self._probabilities()[inside].sum())


def _parabolic_peak(axis: FloatArray, log_p: FloatArray, index: int) -> float:
    """The peak between grid cells: the vertex of the parabola through three log-probabilities
    (exact for a Gaussian)."""
    if index == 0 or index == len(axis) - 1:
        return float(axis[index])
    below, here, above = (float(v) for v in log_p[index - 1 : index + 2])
    curvature = below - 2.0 * here + above
    if not (math.isfinite(curvature) and curvature < 0.0):
        return float(axis[index])
    step = float(axis[1] - axis[0])
    return float(axis[index] + 0.5 * step * (below - above) / curvature)


def spiral_radius(estimate: BeliefEstimate, coverage_sigmas: float, lo: float, hi: float) -> float:
    """The radius a spiral from the belief's mode must reach to cover it.

    Args:
        estimate: The belief's estimate.
        coverage_sigmas: Multiple of the per-axis sigma to cover (2.45: 95 % of a 2-D
            Gaussian, whose spread is sqrt(2) sigma).
        lo: Smallest radius searched, mm.
        hi: Largest radius searched, mm.

    Returns:
        ``coverage_sigmas * spread / sqrt(2)`` clamped to ``[lo, hi]``.
    """
    return float(min(max(coverage_sigmas * estimate.spread_mm / math.sqrt(2.0), lo), hi))
