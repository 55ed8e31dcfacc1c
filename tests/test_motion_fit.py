"""The fit verdict: walls at zero force, the free set a mate allows, and what fails it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_insert.config import WiggleConfig, config_from_dict
from bt_insert.errors import ConfigError
from bt_insert.motion.fit import (
    CONSUMER_CONNECTOR_PLAY_MM,
    axis_name,
    disc_free_set,
    judge_fit,
    mate_free_set,
    probe_axes_deg,
    travel_limits,
    width_mm,
    zero_force_position,
)

AXES = probe_axes_deg(4)
SQUARE = np.array([[-0.3, -0.3], [0.3, -0.3], [0.3, 0.3], [-0.3, 0.3]])
"""The free set of a round plug in the square it is inscribed in, 0.6 mm of play a side."""


@pytest.mark.parametrize("stiffness", [2.0, 5.0, 50.0])
def test_the_wall_is_where_the_force_ramp_crosses_zero_whatever_the_stiffness(
    stiffness: float,
) -> None:
    wall = 0.12
    onset_force, wall_force = 1.0, 2.0
    onset = wall + onset_force / stiffness
    reached = wall + wall_force / stiffness
    assert zero_force_position(onset, onset_force, reached, wall_force) == pytest.approx(wall)


def test_a_flat_ramp_or_bad_numbers_give_no_extrapolation() -> None:
    assert zero_force_position(0.3, 1.0, 0.5, 1.0) == 0.3
    # A wall never pulls: a ramp that goes backwards is taken as rigid.
    assert zero_force_position(0.3, 1.0, 0.2, 2.0) == 0.3
    assert math.isnan(zero_force_position(math.nan, 1.0, 0.5, 2.0))


def test_the_probe_centres_along_x_and_y_before_the_diagonals() -> None:
    assert probe_axes_deg(2) == (0.0, 90.0)
    assert probe_axes_deg(4) == (0.0, 90.0, 45.0, 135.0)
    assert probe_axes_deg(3) == pytest.approx((0.0, 60.0, 120.0))
    assert probe_axes_deg(6) == pytest.approx((0.0, 90.0, 30.0, 60.0, 120.0, 150.0))
    with pytest.raises(ValueError, match="at least 2"):
        probe_axes_deg(1)
    assert [axis_name(a) for a in AXES] == ["x", "y", "45 deg", "135 deg"]


def test_a_disc_is_as_wide_as_its_play_in_every_direction() -> None:
    disc = disc_free_set(0.6)
    for angle in np.linspace(0.0, math.pi, 37):
        assert 0.6 * 0.999 <= width_mm(disc, float(angle)) <= 0.6 + 1e-12


def test_a_square_free_set_is_wider_along_its_diagonals_than_its_sides() -> None:
    assert width_mm(SQUARE, 0.0) == pytest.approx(0.6)
    assert width_mm(SQUARE, math.pi / 2) == pytest.approx(0.6)
    assert width_mm(SQUARE, math.pi / 4) == pytest.approx(0.6 * math.sqrt(2.0))
    # A rectangle of the play along each side (a USB-A plug): the diagonal takes both.
    rect = np.array([[-0.2, -0.15], [0.2, -0.15], [0.2, 0.15], [-0.2, 0.15]])
    assert width_mm(rect, math.pi / 4) == pytest.approx(0.7 / math.sqrt(2.0))


def test_an_equilateral_triangle_is_as_wide_as_its_side_across_its_height() -> None:
    r = 0.3  # inradius: a triangle plug in its mate with 0.3 mm of clearance on each side
    triangle = np.array([[0.0, 2 * r], [-math.sqrt(3) * r, -r], [math.sqrt(3) * r, -r]])
    assert width_mm(triangle, 0.0) == pytest.approx(2 * math.sqrt(3) * r)
    assert width_mm(triangle, math.pi / 2) == pytest.approx(3 * r)
    # Points inside change nothing: only the hull counts.
    assert width_mm(np.vstack([triangle, [[0.0, 0.0]]]), 0.3) == pytest.approx(
        width_mm(triangle, 0.3)
    )


def test_the_limits_turn_with_the_plug_in_the_gripper() -> None:
    tolerance = 0.1
    straight = travel_limits(SQUARE, AXES, 0.0, tolerance)
    assert straight == pytest.approx((0.7, 0.7, 0.6 * math.sqrt(2) + 0.1, 0.6 * math.sqrt(2) + 0.1))
    # Held 45 degrees turned, the square's corners lie along the tool's axes.
    turned = travel_limits(SQUARE, AXES, math.pi / 4, tolerance)
    assert turned == pytest.approx((0.6 * math.sqrt(2) + 0.1,) * 2 + (0.7, 0.7))


def test_a_round_plug_in_a_square_opening_is_too_loose_along_the_diagonals() -> None:
    wiggle = WiggleConfig()
    mate = travel_limits(disc_free_set(0.6), AXES, 0.0, wiggle.play_tolerance_mm)
    # What the probe reads of the printed circle in its square: its mate's play along the
    # sides, 1.41 times it along the diagonals.
    in_square = (0.55, 0.55, 0.78, 0.78)
    verdict = judge_fit(in_square, AXES, None, mate, wiggle.travel_mm)
    assert not verdict.fits
    assert verdict.reason.startswith("too loose for a mate along tool 45 deg: 0.78 mm")
    in_mate = judge_fit((0.52, 0.54, 0.53, 0.52), AXES, None, mate, wiggle.travel_mm)
    assert in_mate.fits and in_mate.reason.startswith("held by walls")
    assert in_mate.max_play_mm == pytest.approx((0.6 + wiggle.play_tolerance_mm,) * 4, abs=1e-3)
    assert in_mate.axes_deg == AXES


def test_no_wall_or_an_unmeasured_axis_never_fits() -> None:
    wiggle = WiggleConfig()
    limits = (0.5,) * 4
    free = judge_fit((0.1, None, None, None), AXES, "+y", limits, wiggle.travel_mm)
    assert not free.fits and "no wall within 1.50 mm along tool +y" in free.reason
    assert free.free_direction == "+y"
    missing = judge_fit((0.1, 0.1, None, 0.1), AXES, None, limits, wiggle.travel_mm)
    assert not missing.fits and "play along tool 45 deg not measured" in missing.reason
    assert not judge_fit((0.1, math.nan, 0.1, 0.1), AXES, None, limits, wiggle.travel_mm).fits
    with pytest.raises(ValueError, match="2 plays, 4 axes"):
        judge_fit((0.1, 0.1), AXES, None, limits, wiggle.travel_mm)


def test_the_free_set_comes_from_the_config_then_the_cell_then_consumer_connectors() -> None:
    configured = WiggleConfig(free_set_mm=((-0.1, -0.1), (0.1, -0.1), (0.1, 0.1), (-0.1, 0.1)))
    assert np.allclose(mate_free_set(configured, SQUARE), configured.free_set_mm)
    disc = mate_free_set(WiggleConfig(expected_play_mm=0.2), SQUARE)
    assert width_mm(disc, 0.0) == pytest.approx(0.2)
    assert np.allclose(mate_free_set(WiggleConfig(), SQUARE), SQUARE)
    default = mate_free_set(WiggleConfig(), None)
    assert width_mm(default, math.pi / 4) == pytest.approx(CONSUMER_CONNECTOR_PLAY_MM, rel=1e-3)


def test_a_free_set_without_area_names_its_key() -> None:
    with pytest.raises(ConfigError, match=r"insertion\.wiggle\.free_set_mm.*no area"):
        config_from_dict({"insertion": {"wiggle": {"free_set_mm": [[0, 0], [0.1, 0], [0.2, 0]]}}})
    with pytest.raises(ConfigError, match=r"insertion\.wiggle\.free_set_mm.*3 vertices"):
        config_from_dict({"insertion": {"wiggle": {"free_set_mm": [[0, 0], [0.1, 0]]}}})
