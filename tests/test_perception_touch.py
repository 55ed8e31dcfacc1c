"""Where the peg touches the plate beside a hole, and what counts as seated from there."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from test_perception_views import candidate_at

from bt_insert.config import Config, with_overrides
from bt_insert.motion.depth import is_past_depth, is_seated
from bt_insert.perception.localisation import HoleCandidate
from bt_insert.perception.touch import plate_height_from_neighbour, touch_point


def _hole(index: int, x: float, y: float, yaw_deg: float = 0.0) -> HoleCandidate:
    return dataclasses.replace(
        candidate_at((x, y, 70.0)), index=index, long_axis_world_yaw=math.radians(yaw_deg)
    )


def test_a_lone_hole_is_touched_across_its_long_axis_at_the_offset() -> None:
    hole = _hole(0, 100.0, 50.0)  # 14 x 4.5 mm, long axis along world x
    point = touch_point([hole], 0, 12.0)
    assert point is not None
    assert point == pytest.approx((100.0, 50.0 + 2.25 + 12.0))


def test_the_touch_follows_the_hole_s_yaw() -> None:
    hole = _hole(0, 0.0, 0.0, yaw_deg=90.0)
    point = touch_point([hole], 0, 10.0)
    assert point is not None
    assert np.hypot(*point) == pytest.approx(2.25 + 10.0)
    assert abs(point[1]) < 1e-9  # across a long axis along y is along x


def test_a_neighbour_on_one_side_sends_the_touch_to_the_clear_side() -> None:
    holes = [_hole(0, 0.0, 0.0), _hole(1, 0.0, 16.0)]
    point = touch_point(holes, 0, 10.0)
    assert point is not None
    assert point[1] < 0.0 or abs(point[0]) > 7.0
    for other in holes[1:]:
        clearance = math.dist(point, other.centroid_world[:2]) - 0.5 * math.hypot(14.0, 4.5)
        assert clearance >= 10.0


def test_a_hole_crowded_on_every_side_has_no_touch_point() -> None:
    ring = [_hole(0, 0.0, 0.0)] + [
        _hole(k + 1, 20.0 * math.cos(a), 20.0 * math.sin(a))
        for k, a in enumerate(np.linspace(0.0, 2.0 * math.pi, 8, endpoint=False))
    ]
    assert touch_point(ring, 0, 12.0) is None


def test_touch_point_rejects_a_bad_index_or_offset() -> None:
    with pytest.raises(ValueError, match="no hole candidate 3"):
        touch_point([_hole(0, 0.0, 0.0)], 3, 10.0)
    with pytest.raises(ValueError, match="offset_mm"):
        touch_point([_hole(0, 0.0, 0.0)], 0, 0.0)


def test_seated_is_the_insertion_depth_on_either_side_and_deeper_is_a_wrong_opening() -> None:
    seat = Config().insertion.seat  # depth_tolerance_mm 0.5
    assert all(is_seated(drop, 10.0, seat) for drop in (9.6, 10.0, 10.4))
    assert not is_seated(9.4, 10.0, seat) and not is_seated(math.nan, 10.0, seat)
    # A USB-A plug turned across a mains inlet's shroud goes in 12 mm: past its mate's stop.
    assert not is_seated(11.9, 10.0, seat) and is_past_depth(11.9, 10.0, seat)
    assert not is_past_depth(10.4, 10.0, seat)


def test_the_clearance_over_a_perceived_plate_follows_its_uncertainty() -> None:
    insertion = Config().insertion
    assert insertion.plate_clearance_mm == pytest.approx(4.0 * 3.0)
    tight = with_overrides(Config(), {"insertion.plate_height_sigma_mm": 0.5}).insertion
    assert tight.plate_clearance_mm == pytest.approx(tight.approach_height_mm)


def _tilted(candidate: HoleCandidate, z: float, slope_x: float) -> HoleCandidate:
    """The candidate on a plate rising ``slope_x`` mm per mm along world x, perceived ``z``."""
    normal = np.array([-slope_x, 0.0, 1.0]) / math.hypot(slope_x, 1.0)
    centre = np.array([candidate.centroid_world[0], candidate.centroid_world[1], z])
    return dataclasses.replace(candidate, centroid_world=centre, normal_world=normal)


def test_a_touched_neighbour_gives_the_plate_height_along_perceptions_slope() -> None:
    # The plate rises 0.02 mm per mm (1.1 degrees); perception's heights are 3 mm off.
    holes = [_tilted(_hole(0, 0.0, 0.0), 73.0, 0.02), _tilted(_hole(1, 40.0, 0.0), 73.8, 0.02)]
    carried = plate_height_from_neighbour(holes, {0: 70.0}, 1, 80.0)
    assert carried is not None
    neighbour, height = carried
    assert neighbour == 0 and height == pytest.approx(70.0 + 0.02 * 40.0, abs=1e-6)


def test_no_touched_neighbour_in_reach_means_touching() -> None:
    holes = [_tilted(_hole(0, 0.0, 0.0), 73.0, 0.0), _tilted(_hole(1, 100.0, 0.0), 73.0, 0.0)]
    assert plate_height_from_neighbour(holes, {0: 70.0}, 1, 80.0) is None
    assert plate_height_from_neighbour(holes, {}, 1, 80.0) is None
    assert plate_height_from_neighbour(holes, {1: 70.0}, 1, 80.0) is None
