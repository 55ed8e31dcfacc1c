"""The re-seat's maths: the re-centring step, the wiggle's figure eight, the lift's ceiling,
the depth a re-seat may free, and the settings that bound them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_insert.config import Config, config_from_dict
from bt_insert.errors import ConfigError, InputError
from bt_insert.motion.depth import is_past_depth, is_seated, is_short
from bt_insert.motion.reseat import figure_eight, lift_ceiling, recentre_step

SEAT = Config().insertion.seat


def test_recentring_moves_the_setpoint_onto_the_plug_along_the_force() -> None:
    # A plug held 0.2 mm along +x of the setpoint stretches a 5 N/mm wrist by 1 N along +x.
    assert np.allclose(recentre_step([1.0, 0.0], 5.0, 3.0), [0.2, 0.0])
    assert np.allclose(recentre_step([-0.6, 0.8], 4.0, 3.0), [-0.15, 0.2])
    assert np.allclose(recentre_step([0.0, 0.0], 5.0, 3.0), [0.0, 0.0])


def test_recentring_bounds_the_force_it_believes_along_its_direction() -> None:
    shift = recentre_step([30.0, -40.0], 5.0, 3.0)
    assert np.hypot(*shift) == pytest.approx(0.6)
    assert np.allclose(shift / np.hypot(*shift), [0.6, -0.8])


@pytest.mark.parametrize(
    ("force", "stiffness", "bound"),
    [([1.0, 0.0], 0.0, 3.0), ([1.0, 0.0], 5.0, 0.0), ([math.nan, 0.0], 5.0, 3.0)],
)
def test_recentring_refuses_bad_input(force: list[float], stiffness: float, bound: float) -> None:
    with pytest.raises(InputError, match="re-centring"):
        recentre_step(force, stiffness, bound)


def test_the_figure_eight_starts_at_its_centre_and_sweeps_the_amplitude_both_ways() -> None:
    amplitude, speed = 0.1, 2.0
    offset, rate = figure_eight(0.0, amplitude, speed)
    assert np.allclose(offset, 0.0)
    # Fastest where it starts, at the centre: the top speed.
    assert np.hypot(*rate) == pytest.approx(speed)
    turn = 2.0 * math.pi * amplitude * math.sqrt(5.0) / speed
    assert turn == pytest.approx(0.70, abs=0.01)
    times = np.linspace(0.0, turn, 2001)
    samples = [figure_eight(t, amplitude, speed) for t in times]
    path = np.array([p for p, _ in samples])
    assert path.max(axis=0) == pytest.approx([amplitude, amplitude], abs=1e-6)
    assert path.min(axis=0) == pytest.approx([-amplitude, -amplitude], abs=1e-6)
    assert max(np.hypot(*r) for _, r in samples) == pytest.approx(speed)
    # It passes the centre twice per turn and repeats.
    assert np.sum(np.all(np.abs(path) < 1e-3, axis=1)) >= 2
    assert np.allclose(figure_eight(times[1200] + turn, amplitude, speed)[0], path[1200])


def test_the_figure_eights_rate_is_its_derivative() -> None:
    dt = 1e-6
    for t in (0.0, 0.07, 0.21, 0.4):
        before, _ = figure_eight(t - dt, 0.1, 2.0)
        after, _ = figure_eight(t + dt, 0.1, 2.0)
        _, rate = figure_eight(t, 0.1, 2.0)
        assert np.allclose(rate, (after - before) / (2 * dt), rtol=1e-5, atol=1e-7)


def test_a_figure_eight_without_amplitude_stays_at_its_centre() -> None:
    offset, rate = figure_eight(0.3, 0.0, 2.0)
    assert not offset.any() and not rate.any()


@pytest.mark.parametrize(
    ("elapsed", "amplitude", "speed"), [(0.1, 0.1, 0.0), (math.inf, 0.1, 2.0), (0.1, -0.1, 2.0)]
)
def test_the_figure_eight_refuses_bad_input(elapsed: float, amplitude: float, speed: float) -> None:
    with pytest.raises(InputError, match="wiggle"):
        figure_eight(elapsed, amplitude, speed)


def test_the_lift_keeps_an_entered_plug_inside_the_opening() -> None:
    insertion = Config().insertion
    ceiling = lift_ceiling(70.0, insertion)
    assert ceiling == pytest.approx(70.0 - 1.0 + 0.5)
    # A plug that entered is at least insertion_depth_mm down: lifted to the ceiling, it is
    # still this far in.
    assert 70.0 - ceiling == pytest.approx(insertion.insertion_depth_mm - SEAT.reseat_lift_mm)


def test_the_settings_keep_the_lift_short_and_the_pull_below_the_push() -> None:
    with pytest.raises(ConfigError, match=r"insertion.*reseat_lift_mm"):
        config_from_dict({"insertion": {"seat": {"reseat_lift_mm": 1.0}}})
    config_from_dict({"insertion": {"insertion_depth_mm": 1.5, "seat": {"reseat_lift_mm": 1.0}}})
    with pytest.raises(ConfigError, match=r"insertion\.seat.*reseat_pull_force_n"):
        config_from_dict({"insertion": {"seat": {"reseat_pull_force_n": 12.5}}})
    with pytest.raises(ConfigError, match=r"insertion\.seat\.reseat_attempts"):
        config_from_dict({"insertion": {"seat": {"reseat_attempts": -1}}})
    assert config_from_dict({"insertion": {"seat": {"reseat_attempts": 0}}})


@pytest.mark.parametrize("drop", [0.0, 1.2, 7.49, 7.5, 8.0, 8.5, 8.51, 12.0])
def test_short_seated_and_past_cover_every_depth_once(drop: float) -> None:
    states = [is_short(drop, 8.0, SEAT), is_seated(drop, 8.0, SEAT), is_past_depth(drop, 8.0, SEAT)]
    assert sum(states) == 1
    assert is_short(drop, 8.0, SEAT) == (drop < 7.5)
    assert not is_short(math.nan, 8.0, SEAT)
