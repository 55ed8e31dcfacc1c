"""Archimedean spiral ``r = b * theta`` walked at constant tangential speed.

The spiral is parameterised by its arc length so a search can advance by ``speed * dt``
each control cycle. The pitch (radial gain per turn) is ``max_radius / turns``, so the
spiral reaches its maximum radius exactly when its turns run out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from bt_insert.config import SpiralConfig
from bt_insert.errors import InputError
from bt_insert.geometry import FloatArray

_NEWTON_ITERATIONS = 20
_NEWTON_TOLERANCE_RAD = 1e-12


@dataclass(frozen=True)
class ArchimedeanSpiral:
    """An Archimedean spiral around the origin of the xy plane, starting along +x.

    Attributes:
        max_radius_mm: Radius at the last turn, mm.
        turns: Number of turns until ``max_radius_mm``.
    """

    max_radius_mm: float
    turns: float

    def __post_init__(self) -> None:
        if not (self.max_radius_mm > 0.0 and math.isfinite(self.max_radius_mm)):
            raise InputError(f"spiral: max_radius_mm must be positive, got {self.max_radius_mm}")
        if not (self.turns > 0.0 and math.isfinite(self.turns)):
            raise InputError(f"spiral: turns must be positive, got {self.turns}")

    @classmethod
    def from_config(cls, config: SpiralConfig) -> ArchimedeanSpiral:
        """Builds the spiral of ``insertion.spiral``.

        Args:
            config: The spiral section.

        Returns:
            The spiral.
        """
        return cls(config.max_radius_mm, config.turns)

    @cached_property
    def pitch_mm(self) -> float:
        """Radial distance between successive turns, mm."""
        return self.max_radius_mm / self.turns

    @cached_property
    def b(self) -> float:
        """Gain of ``r = b * theta``, mm per radian."""
        return self.pitch_mm / (2.0 * math.pi)

    @property
    def max_theta(self) -> float:
        """Polar angle at the end of the spiral, rad."""
        return 2.0 * math.pi * self.turns

    @cached_property
    def length_mm(self) -> float:
        """Arc length of the whole spiral, mm."""
        return self.arc_length(self.max_theta)

    def radius(self, theta: float) -> float:
        """Radius at a polar angle.

        Args:
            theta: Polar angle, rad (>= 0).

        Returns:
            ``b * theta`` in mm.
        """
        return self.b * theta

    def arc_length(self, theta: float) -> float:
        """Arc length from the centre to a polar angle.

        Args:
            theta: Polar angle, rad (>= 0).

        Returns:
            Length in mm: ``b / 2 * (theta * sqrt(1 + theta^2) + asinh(theta))``.
        """
        return 0.5 * self.b * (theta * math.sqrt(1.0 + theta * theta) + math.asinh(theta))

    def theta_at(self, arc_length_mm: float, guess: float | None = None) -> float:
        """Polar angle reached after an arc length (inverse of :meth:`arc_length`).

        Args:
            arc_length_mm: Length walked from the centre, mm; clipped to ``[0, length_mm]``.
            guess: Starting point for Newton's method, e.g. the previous cycle's angle; the
                small-angle approximation is used when omitted.

        Returns:
            The polar angle in ``[0, max_theta]``.
        """
        s = min(max(arc_length_mm, 0.0), self.length_mm)
        if s == 0.0:
            return 0.0
        # sqrt(2 s / b) is exact near the centre and an upper bound further out, which
        # keeps Newton on the convex side of the arc-length curve.
        theta = math.sqrt(2.0 * s / self.b) if guess is None or guess <= 0.0 else guess
        for _ in range(_NEWTON_ITERATIONS):
            step = (self.arc_length(theta) - s) / (self.b * math.sqrt(1.0 + theta * theta))
            theta = max(theta - step, 0.0)
            if abs(step) < _NEWTON_TOLERANCE_RAD:
                break
        return min(theta, self.max_theta)

    def point(self, theta: float) -> FloatArray:
        """Offset of the spiral from its centre at a polar angle.

        Args:
            theta: Polar angle, rad.

        Returns:
            ``(x, y)`` in mm.
        """
        r = self.b * theta
        return np.array([r * math.cos(theta), r * math.sin(theta)])

    def velocity(self, theta: float, speed_mm_s: float) -> FloatArray:
        """Velocity of a point walking the spiral at a constant tangential speed.

        Args:
            theta: Polar angle, rad.
            speed_mm_s: Tangential speed, mm/s.

        Returns:
            ``(vx, vy)`` in mm/s, of norm ``speed_mm_s``.
        """
        c, s = math.cos(theta), math.sin(theta)
        direction = np.array([c - theta * s, s + theta * c])
        return direction * (speed_mm_s / math.sqrt(1.0 + theta * theta))

    def turns_at(self, theta: float) -> float:
        """Turns completed at a polar angle.

        Args:
            theta: Polar angle, rad.

        Returns:
            ``theta / (2 pi)``.
        """
        return theta / (2.0 * math.pi)
