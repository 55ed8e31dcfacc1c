"""Admittance law: sign, clipping, validation, and convergence against a spring."""

from __future__ import annotations

import math

import pytest

from bt_insert.config import AdmittanceConfig
from bt_insert.errors import InputError
from bt_insert.motion.admittance import AdmittanceLaw, admittance_speed


def test_speed_presses_when_force_is_low_and_backs_off_when_high() -> None:
    assert admittance_speed(0.0, 1.0, 0.5, 5.0) == pytest.approx(2.0)
    assert admittance_speed(1.0, 1.0, 0.5, 5.0) == 0.0
    assert admittance_speed(1.5, 1.0, 0.5, 5.0) == pytest.approx(-1.0)


def test_speed_is_clipped_both_ways() -> None:
    assert admittance_speed(-10.0, 1.0, 0.5, 5.0) == pytest.approx(5.0)
    assert admittance_speed(100.0, 1.0, 0.5, 5.0) == pytest.approx(-5.0)


@pytest.mark.parametrize(
    ("measured", "desired", "damping", "max_speed", "match"),
    [
        (0.0, 1.0, 0.0, 5.0, "damping"),
        (0.0, 1.0, 0.5, -1.0, "max speed"),
        (math.nan, 1.0, 0.5, 5.0, "finite"),
        (0.0, math.inf, 0.5, 5.0, "finite"),
    ],
)
def test_invalid_parameters_are_refused(
    measured: float, desired: float, damping: float, max_speed: float, match: str
) -> None:
    with pytest.raises(InputError, match=match):
        admittance_speed(measured, desired, damping, max_speed)


def test_law_from_config_binds_the_section() -> None:
    law = AdmittanceLaw.from_config(
        AdmittanceConfig(damping_n_s_per_mm=0.25, max_speed_mm_s=3.0), 2.0
    )
    assert law.speed(1.0) == pytest.approx(3.0)
    assert law.speed(2.5) == pytest.approx(-2.0)


def test_law_refuses_bad_damping_at_construction() -> None:
    with pytest.raises(InputError, match="damping"):
        AdmittanceLaw(1.0, -0.5, 5.0)


def test_law_settles_on_the_desired_force_against_a_spring() -> None:
    # Tool starting 1 mm above a 40 N/mm surface, integrated at a 3.5 ms cycle.
    law = AdmittanceLaw(1.0, 0.5, 5.0)
    stiffness, dt = 40.0, 0.0035
    gap = 1.0
    forces = []
    for _ in range(2000):
        force = max(0.0, -gap) * stiffness
        forces.append(force)
        gap -= law.speed(force) * dt
    assert forces[-1] == pytest.approx(1.0, abs=1e-6)
    assert max(forces) <= 1.0 + 1e-9
