"""The geometric scorer on views rendered by the simulator and cut by perception.

Each hole of ``nuc-backpanel`` is seen by a close-up camera 150 mm straight above it and
cropped like a detected hole; each real plug of the scene is seen by the simulated peg
camera. The ground
truth (which hole, which yaw) is only used in the assertions.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_insert.cell import CameraIntrinsics, RGBDFrame, VirtualClock
from bt_insert.config import Config
from bt_insert.geometry import tool_down_pose
from bt_insert.perception.view_capture import (
    canonical_hole_view,
    crop_hole_view,
    peg_views_from_camera,
)
from bt_insert.perception.yaw import four_rotations, min_area_rect_theta
from bt_insert.scoring.geometric import GeometricScorer
from bt_insert.scoring.ranking import rank
from bt_insert.sim import shapes
from bt_insert.sim.camera import PegCamera
from bt_insert.sim.field_cache import RayCastSettings
from bt_insert.sim.renderer import render
from bt_insert.sim.scene import PlacedHole, Scene, rotational_period
from bt_insert.sim.scene_file import load_scene
from bt_insert.views import View, ViewPair

CONFIG = Config()
FULL = CameraIntrinsics.d435_1280x720()
CLOSE_UP = CameraIntrinsics(width=256, height=256, fx=FULL.fx, fy=FULL.fy, cx=127.5, cy=127.5)


@pytest.fixture(scope="module")
def scene() -> Scene:
    return load_scene("nuc-backpanel", seed=0)


def hole_cross_view(scene: Scene, hole: PlacedHole) -> View:
    centre = hole.T_world_hole[:3, 3]
    T_world_camera = tool_down_pose(centre[0], centre[1], centre[2] + 150.0, 0.0)
    result = render(
        scene,
        CLOSE_UP,
        T_world_camera,
        rng=np.random.default_rng(hole.index),
        settings=RayCastSettings(grid_resolution_mm=0.1),
    )
    frame = RGBDFrame(result.rgb, result.depth_mm, CLOSE_UP, T_world_camera)
    return crop_hole_view(frame, centre, "cross", CONFIG, 2.0 * hole.spec.radius)


@pytest.fixture(scope="module")
def views(scene: Scene) -> dict[str, tuple[View, ViewPair]]:
    out = {}
    for hole in scene.holes:
        peg = peg_views_from_camera(PegCamera(scene.peg(hole.name), VirtualClock()), CONFIG)
        out[hole.name] = (hole_cross_view(scene, hole), peg)
    return out


def test_every_plug_finds_its_receptacle(views: dict[str, tuple[View, ViewPair]]) -> None:
    names = list(views)
    holes = [ViewPair(cross, cross) for cross, _ in views.values()]  # only cross views are read
    scorer = GeometricScorer()
    for name, (_, peg) in views.items():
        answers = scorer.score_holes(peg, holes)
        assert names[rank(answers)[0]] == name
        # No other receptacle is taken for a fit. (A plug is smaller than its opening, so
        # the fit of a USB-A plug in its roomy receptacle can fall short of a sure Yes.)
        assert not any(a.yes for n, a in zip(names, answers, strict=True) if n != name), name


def test_every_peg_finds_its_yaw(scene: Scene, views: dict[str, tuple[View, ViewPair]]) -> None:
    scorer = GeometricScorer()
    for name, (cross, peg) in views.items():
        assert cross.mask is not None
        theta = min_area_rect_theta(cross.mask)
        rotations = four_rotations(canonical_hole_view(cross, theta))
        best = rank(scorer.score_rotations(peg, [ViewPair(r, r) for r in rotations]))[0]
        hole = scene.hole(name)
        period = math.degrees(rotational_period(hole.spec))
        if period == 0.0:
            continue  # round: every yaw is right
        # phi = theta + rotation must equal the hole's yaw modulo its symmetry period.
        error = (theta + 90.0 * best - math.degrees(hole.yaw) + period / 2) % period - period / 2
        assert abs(error) < 10.0, f"{name}: rotation {90 * best} off by {error:.1f} degrees"


def test_a_plug_silhouette_is_its_mating_front_not_its_housing(
    scene: Scene, views: dict[str, tuple[View, ViewPair]]
) -> None:
    # The housing behind the plug's front enters no opening: the scorer's peg outline is
    # the shell (with the recesses it frames), whatever the housing's size.
    scorer = GeometricScorer()
    for name in ("hdmi", "usb-a", "dc-jack"):
        cross, peg_views = views[name]
        plug = scene.peg(name)
        assert plug.housing is not None
        peg_sil, _ = scorer.silhouettes(peg_views.cross, cross)
        area = float(peg_sil.outline.sum()) * scorer.grid_mm**2
        front = abs(shapes.area(plug.outline_mm))
        housing = abs(shapes.area(plug.housing.outline_mm))
        assert abs(area - front) < 0.25 * front, (name, area, front)
        assert area < 0.5 * (front + housing), (name, area, housing)
