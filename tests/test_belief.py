"""The hole belief grid: priors, searches that missed, entries, pauses, and the spiral it sizes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_insert.belief import HoleBelief, spiral_radius
from bt_insert.errors import InputError


def prior(sigma: float = 2.4) -> HoleBelief:
    return HoleBelief.gaussian((100.0, -20.0), sigma, 0.2)


def test_the_prior_has_perceptions_mean_and_sigma() -> None:
    estimate = prior().estimate()
    assert estimate.mean_xy_mm == pytest.approx((100.0, -20.0), abs=1e-6)
    assert estimate.mode_xy_mm == pytest.approx((100.0, -20.0), abs=1e-6)
    assert estimate.axes()[0] == pytest.approx(2.4, rel=0.01)
    assert estimate.axes()[1] == pytest.approx(2.4, rel=0.01)
    # A 2-D Gaussian's root mean square distance is sqrt(2) sigma.
    assert estimate.spread_mm == pytest.approx(2.4 * math.sqrt(2.0), rel=0.01)


def test_an_entry_moves_the_aim_onto_the_point_it_entered() -> None:
    point = (102.0, -21.0)
    estimate = prior().entered(point, 0.5, 0.9, math.pi * 6.5**2).estimate()
    # The posterior's peak is the entry pulled a little towards the prior (sigma 0.5 vs 2.4).
    pull = 2.4**2 / (2.4**2 + 0.5**2)
    expected = (100.0 + 2.0 * pull, -20.0 - 1.0 * pull)
    assert estimate.mode_xy_mm == pytest.approx(expected, abs=0.1)
    assert spiral_radius(estimate, 2.45, 1.0, 6.0) < spiral_radius(
        prior().estimate(), 2.45, 1.0, 6.0
    )


def test_an_entry_that_may_be_another_opening_keeps_some_doubt() -> None:
    sure = prior().entered((102.0, -20.0), 0.5, 1.0, math.pi * 36.0)
    doubtful = prior().entered((102.0, -20.0), 0.5, 0.5, math.pi * 36.0)
    assert doubtful.mass_within((102.0, -20.0), 1.5) < sure.mass_within((102.0, -20.0), 1.5)
    assert sure.mass_within((102.0, -20.0), 1.5) > 0.95


def test_a_missed_search_moves_mass_out_of_the_disc_it_covered() -> None:
    before = prior()
    after = before.searched((100.0, -20.0), 3.0, 0.5, 0.9)
    inside_before = before.mass_within((100.0, -20.0), 3.5)
    inside_after = after.mass_within((100.0, -20.0), 3.5)
    # Bayes with a 90 % detection: the disc keeps a tenth of its odds.
    odds_before = inside_before / (1.0 - inside_before)
    assert inside_after / (1.0 - inside_after) == pytest.approx(0.1 * odds_before, rel=0.05)
    assert after.estimate().spread_mm > before.estimate().spread_mm


@pytest.mark.parametrize("radius", [1.0, 2.0, 3.0])
def test_after_a_centred_miss_the_next_search_starts_from_the_mean_not_a_point_of_the_ring(
    radius: float,
) -> None:
    # The disc searched without entering leaves a ring; its highest cell is an accident
    # of the grid and of the spiral's path, as likely as the cell across the ring.
    estimate = prior().searched((100.0, -20.0), radius, 0.5, 0.7).estimate()
    assert estimate.mode_xy_mm == pytest.approx(estimate.mean_xy_mm, abs=1e-9)
    assert estimate.mean_xy_mm == pytest.approx((100.0, -20.0), abs=0.05)


def test_a_hole_3_mm_off_missed_by_the_first_spiral_is_found_by_the_next() -> None:
    """A first spiral of 2 mm around the estimate misses a hole 3 mm east; the search that
    follows from the updated belief reaches it."""
    truth = (103.0, -20.0)
    belief = HoleBelief.gaussian((100.0, -20.0), 1.0, 0.1)
    first = spiral_radius(belief.estimate(), 2.45, 0.5, 6.0)
    assert math.dist(belief.estimate().mode_xy_mm, truth) > first + 0.5
    # The spiral felt the hole's lead-in at its east edge as it passed (a pause), and
    # never entered.
    after = belief.searched((100.0, -20.0), first, 0.5, 0.9).brushed((102.4, -20.0), 1.5, 0.3)
    estimate = after.estimate()
    second = spiral_radius(estimate, 2.45, 0.5, 6.0)
    assert math.dist(estimate.mode_xy_mm, truth) <= second


def test_pauses_pull_the_belief_towards_them_but_only_by_their_weight() -> None:
    weak = prior().brushed((103.0, -20.0), 2.0, 0.1).estimate()
    strong = prior().brushed((103.0, -20.0), 2.0, 0.6).estimate()
    assert 100.0 < weak.mean_xy_mm[0] < strong.mean_xy_mm[0] < 103.0


def test_evidence_that_rules_out_every_cell_keeps_the_belief() -> None:
    before = prior(1.0)
    after = before.searched((100.0, -20.0), 50.0, 0.5, 1.0)
    assert after.estimate() == before.estimate()


def test_the_spiral_radius_is_clamped() -> None:
    assert spiral_radius(prior(10.0).estimate(), 2.45, 1.0, 6.0) == 6.0
    assert spiral_radius(prior(0.1).estimate(), 2.45, 1.0, 6.0) == 1.0


@pytest.mark.parametrize(
    ("mean", "sigma", "resolution"),
    [((0.0, math.nan), 1.0, 0.2), ((0.0, 0.0), 0.0, 0.2), ((0.0, 0.0), 1.0, -1.0)],
)
def test_bad_priors_are_refused(mean: tuple[float, float], sigma: float, resolution: float) -> None:
    with pytest.raises(InputError):
        HoleBelief.gaussian(mean, sigma, resolution)


def test_the_grid_must_match_its_axes() -> None:
    with pytest.raises(InputError, match="does not match"):
        HoleBelief(np.zeros(3), np.zeros(4), np.zeros((3, 3)))


def test_the_estimate_serialises_its_ellipse() -> None:
    data = prior().entered((101.0, -19.0), 0.5, 0.9, 100.0).estimate().to_dict()
    assert set(data) >= {"mean_xy_mm", "covariance_mm2", "mode_xy_mm", "sigma_major_mm"}
