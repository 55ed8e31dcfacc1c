"""Archimedean spiral: pitch, arc length and its inverse, points and velocities."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bt_insert.config import SpiralConfig
from bt_insert.errors import InputError
from bt_insert.motion.spiral import ArchimedeanSpiral

PAPER = ArchimedeanSpiral(max_radius_mm=5.0, turns=10.0)


def test_pitch_and_gain_follow_radius_and_turns() -> None:
    assert PAPER.pitch_mm == pytest.approx(0.5)
    assert PAPER.b == pytest.approx(0.5 / (2 * math.pi))
    assert PAPER.radius(PAPER.max_theta) == pytest.approx(5.0)
    assert PAPER.turns_at(PAPER.max_theta) == pytest.approx(10.0)


def test_from_config_uses_the_spiral_section() -> None:
    spiral = ArchimedeanSpiral.from_config(SpiralConfig(max_radius_mm=3.0, turns=4.0))
    assert spiral.pitch_mm == pytest.approx(0.75)


def test_arc_length_matches_the_polyline_through_the_points() -> None:
    thetas = np.linspace(0.0, PAPER.max_theta, 200_001)
    points = np.array([PAPER.point(t) for t in thetas[::50]])
    dense = PAPER.b * thetas[:, None] * np.column_stack([np.cos(thetas), np.sin(thetas)])
    polyline = float(np.sum(np.linalg.norm(np.diff(dense, axis=0), axis=1)))
    assert PAPER.length_mm == pytest.approx(polyline, rel=1e-6)
    # Sanity on the closed form against pi * R * turns, the ring-sum approximation.
    assert PAPER.length_mm == pytest.approx(math.pi * 5.0 * 10.0, rel=0.01)
    assert np.allclose(np.linalg.norm(points, axis=1), PAPER.b * thetas[::50])


@settings(max_examples=200, deadline=None)
@given(fraction=st.floats(0.0, 1.0), guess_offset=st.floats(-3.0, 3.0))
def test_theta_at_inverts_arc_length(fraction: float, guess_offset: float) -> None:
    theta = fraction * PAPER.max_theta
    s = PAPER.arc_length(theta)
    assert PAPER.theta_at(s) == pytest.approx(theta, abs=1e-9)
    guess = max(theta + guess_offset, 0.0)
    assert PAPER.theta_at(s, guess) == pytest.approx(theta, abs=1e-9)


def test_theta_at_clips_to_the_spiral() -> None:
    assert PAPER.theta_at(-1.0) == 0.0
    assert PAPER.theta_at(PAPER.length_mm + 10.0) == pytest.approx(PAPER.max_theta)


@pytest.mark.parametrize("theta", [0.0, 0.3, 5.0, 40.0, 62.0])
def test_velocity_has_the_tangential_speed_and_follows_the_curve(theta: float) -> None:
    speed = 4.0
    velocity = PAPER.velocity(theta, speed)
    assert np.linalg.norm(velocity) == pytest.approx(speed)
    dt = 1e-6
    s = PAPER.arc_length(theta)
    ahead = PAPER.point(PAPER.theta_at(s + speed * dt))
    assert np.allclose((ahead - PAPER.point(theta)) / dt, velocity, atol=1e-3)


@pytest.mark.parametrize(
    ("radius", "turns"), [(0.0, 10.0), (5.0, 0.0), (-1.0, 3.0), (math.inf, 2.0)]
)
def test_invalid_spirals_are_refused(radius: float, turns: float) -> None:
    with pytest.raises(InputError, match="spiral"):
        ArchimedeanSpiral(radius, turns)
