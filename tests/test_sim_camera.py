"""Simulated wrist camera and peg camera."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_insert.cell import Camera, CameraIntrinsics, VirtualClock
from bt_insert.config import Config
from bt_insert.errors import InputError
from bt_insert.geometry import invert, tool_down_pose, transform_points
from bt_insert.sim import shapes
from bt_insert.sim.camera import PegCamera, SimCamera
from bt_insert.sim.heightfield import LABEL_PEG, LABEL_PLATE
from bt_insert.sim.peg import PegFeature, PegSpec, peg_for
from bt_insert.sim.robot import SimRobot
from bt_insert.sim.scene import Scene
from bt_insert.sim.scene_file import load_scene

SMALL = CameraIntrinsics.d435_1280x720().scaled(320, 180)


@pytest.fixture(scope="module")
def scene() -> Scene:
    return load_scene("nuc-backpanel", seed=4)


def wrist_camera(
    scene: Scene, hole_index: int, noise: str = "none", seed: int = 0
) -> tuple[SimCamera, SimRobot]:
    """A wrist camera and its robot, which holds the camera 300 mm above a hole (the D435
    sees nothing closer than 280 mm)."""
    T_tool_camera = Config().cell.hand_eye
    hole = scene.holes[hole_index]
    # At yaw 0 the tool x axis is world x and the tool z axis points down, so the camera
    # offset (-60, 0, -80) in the tool frame is (-60, 0, +80) in the world.
    x, y = hole.xy
    pose = tool_down_pose(x - T_tool_camera[0, 3], y, hole.top_z + 300.0 + T_tool_camera[2, 3], 0.0)
    robot = SimRobot(0.0035, pose)
    clock = VirtualClock(12.5)
    return SimCamera(scene, robot, T_tool_camera, SMALL, clock, noise=noise, seed=seed), robot


def project(
    K: CameraIntrinsics, T_world_camera: np.ndarray, point: np.ndarray
) -> tuple[float, float]:
    cam = transform_points(invert(T_world_camera), point)
    return K.fx * cam[0] / cam[2] + K.cx, K.fy * cam[1] / cam[2] + K.cy


def test_wrist_camera_renders_from_the_robot_pose(scene: Scene) -> None:
    camera, robot = wrist_camera(scene, 1)
    assert isinstance(camera, Camera)
    frame = camera.capture().check()
    np.testing.assert_allclose(frame.T_world_camera, robot.read_pose() @ camera.hand_eye)
    assert frame.timestamp == 12.5
    assert frame.intrinsics == SMALL
    hole = scene.holes[1]
    np.testing.assert_allclose(
        frame.T_world_camera[:3, 3], [*hole.xy, hole.top_z + 300.0], atol=1e-9
    )
    u, v = project(SMALL, frame.T_world_camera, hole.T_world_hole[:3, 3])
    labels = camera.last_labels
    assert labels is not None
    assert labels[round(v), round(u)] == hole.label
    assert frame.depth_mm[round(v), round(u)] > 300
    # Away from the hole the camera sees the plate at 300 mm.
    plate = labels == LABEL_PLATE
    assert np.median(frame.depth_mm[plate]) == 300


def test_wrist_camera_follows_the_robot(scene: Scene) -> None:
    camera, robot = wrist_camera(scene, 0)
    first = camera.capture()
    moved = robot.read_pose()
    moved[0, 3] += 5.0
    robot.command(moved)
    robot.step(0.0035)
    second = camera.capture()
    assert second.T_world_camera[0, 3] == pytest.approx(first.T_world_camera[0, 3] + 5.0)
    assert not np.array_equal(first.depth_mm, second.depth_mm)


def test_wrist_camera_noise_is_seeded(scene: Scene) -> None:
    a, _ = wrist_camera(scene, 3, noise="realistic", seed=7)
    b, _ = wrist_camera(scene, 3, noise="realistic", seed=7)
    frames_a = [a.capture(), a.capture()]
    frames_b = [b.capture(), b.capture()]
    for fa, fb in zip(frames_a, frames_b, strict=True):
        np.testing.assert_array_equal(fa.depth_mm, fb.depth_mm)
        np.testing.assert_array_equal(fa.rgb, fb.rgb)
    # Each new frame draws new noise.
    assert np.any(frames_a[0].depth_mm != frames_a[1].depth_mm)


def test_wrist_camera_refuses_bad_input(scene: Scene) -> None:
    robot = SimRobot(0.0035, tool_down_pose(0.0, 0.0, 300.0))
    sheared = np.eye(4)
    sheared[0, 1] = 0.3
    with pytest.raises(InputError, match="T_tool_camera"):
        SimCamera(scene, robot, sheared, SMALL, VirtualClock())
    with pytest.raises(InputError, match="noise profile 'grainy'"):
        SimCamera(scene, robot, np.eye(4), SMALL, VirtualClock(), noise="grainy")


def cross_section(peg: PegSpec, step: float = 0.02) -> tuple[float, np.ndarray]:
    """Area and centroid of the peg's cross-section, recesses included, finely sampled."""
    x0, y0, x1, y1 = shapes.bounds(np.vstack(peg.footprint))
    gx, gy = np.meshgrid(np.arange(x0, x1, step) + step / 2, np.arange(y0, y1, step) + step / 2)
    points = np.column_stack([gx.ravel(), gy.ravel()])
    on_peg = np.isfinite(peg.profile(points))
    return on_peg.sum() * step**2, points[on_peg].mean(axis=0)


@pytest.mark.parametrize("name", ["hdmi", "usb-a", "usb-c", "rj45", "dc-jack"])
def test_peg_cross_view_shows_the_tip_face_at_scale(scene: Scene, name: str) -> None:
    peg = peg_for(scene.hole(name).spec)
    camera = PegCamera(peg, VirtualClock(3.0))
    frame = camera.capture_cross().check()
    assert frame.timestamp == 3.0
    labels = camera.last_labels
    assert labels is not None
    # The tip face is at the camera distance; a recess (the tongue's) lies behind it.
    face = (labels == LABEL_PEG) & (frame.depth_mm == round(camera.distance_mm))
    assert face.any() and np.all(frame.depth_mm[labels == LABEL_PEG] >= camera.distance_mm - 1)
    face = labels == LABEL_PEG
    area_mm2, centroid_mm = cross_section(peg)
    assert face.sum() == pytest.approx(area_mm2 / camera.mm_per_px**2, rel=0.05)
    # The peg origin (tip centre) is on the optical axis; the view is mirrored in x.
    vs, us = np.nonzero(face)
    centre = centroid_mm / camera.mm_per_px
    assert us.mean() - frame.intrinsics.cx == pytest.approx(-centre[0], abs=1.0)
    assert frame.intrinsics.cy - vs.mean() == pytest.approx(centre[1], abs=1.0)


def keyed_peg() -> PegSpec:
    """A 10 x 4 mm peg with a 2 x 2 mm tab on its +x end, 1 mm above the tip."""
    tab = PegFeature("key", shapes.rect(2.0, 2.0) + np.array([6.0, 0.0]), 1.0)
    return PegSpec("keyed", shapes.rect(10.0, 4.0), tabs=(tab,))


def test_peg_view_from_below_is_mirrored_left_right() -> None:
    camera = PegCamera(keyed_peg(), VirtualClock())
    frame = camera.capture_cross()
    tab = frame.depth_mm == round(camera.distance_mm + 1.0)
    vs, us = np.nonzero(tab)
    cx, cy = frame.intrinsics.cx, frame.intrinsics.cy
    # Seen from below, the +x tab is on the image's left; image up is still +y.
    assert us.mean() - cx == pytest.approx(-6.0 / camera.mm_per_px, abs=1.0)
    assert vs.mean() == pytest.approx(cy, abs=1.0)
    # A horizontal flip gives the view from above, as the mating hole is seen.
    flipped = frame.depth_mm[:, ::-1] == round(camera.distance_mm + 1.0)
    assert np.nonzero(flipped)[1].mean() - cx == pytest.approx(6.0 / camera.mm_per_px, abs=1.0)


def test_peg_view_up_is_plus_y() -> None:
    tab = PegFeature("key", shapes.rect(2.0, 2.0) + np.array([0.0, 3.0]), 1.0)
    camera = PegCamera(PegSpec("up", shapes.rect(4.0, 4.0), tabs=(tab,)), VirtualClock())
    frame = camera.capture_cross()
    vs, _ = np.nonzero(frame.depth_mm == round(camera.distance_mm + 1.0))
    assert frame.intrinsics.cy - vs.mean() == pytest.approx(3.0 / camera.mm_per_px, abs=1.0)


def test_peg_angled_view_shows_the_tip_and_the_body(scene: Scene) -> None:
    camera = PegCamera(peg_for(scene.hole("rj45").spec), VirtualClock())
    frame = camera.capture_angled(30.0).check()
    K = frame.intrinsics
    c = (round(K.cy), round(K.cx))
    assert camera.last_labels is not None and camera.last_labels[c] == LABEL_PEG
    # The camera looks at the tip centre from its distance (150 mm).
    d = camera.distance_mm
    assert frame.depth_mm[c] == d == 150
    # The camera sits below the tip, on the yaw frame's -y side (tool +y: the tool frame is
    # the yaw frame turned half a turn about x), 30 degrees off the tool axis (tool +z).
    eye = frame.T_world_camera[:3, 3]
    assert eye[2] == pytest.approx(d * math.cos(math.radians(30)))
    assert eye[1] == pytest.approx(d * math.sin(math.radians(30)))
    peg = camera.last_labels == LABEL_PEG
    assert camera.last_result is not None
    sides = camera.last_result.normals
    side = peg & (np.abs(sides[..., 2]) < 1e-6)
    assert side.sum() > 0.5 * (peg & ~side).sum()
    # The side faces are farther than the tip face: the body goes up, away from the camera.
    assert np.median(frame.depth_mm[side]) > frame.depth_mm[c]


def test_peg_camera_is_a_camera_and_refuses_bad_input() -> None:
    camera = PegCamera(keyed_peg(), VirtualClock(), noise="realistic", seed=3)
    assert isinstance(camera, Camera)
    frame = camera.capture().check()
    again = PegCamera(keyed_peg(), VirtualClock(), noise="realistic", seed=3).capture()
    np.testing.assert_array_equal(frame.depth_mm, again.depth_mm)
    with pytest.raises(InputError, match="angle_deg"):
        camera.capture_angled(95.0)
    with pytest.raises(InputError, match="distance_mm"):
        PegCamera(keyed_peg(), VirtualClock(), distance_mm=0.0)
