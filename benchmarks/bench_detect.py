"""Hole localisation on a 1280x720 overview: bounding-box crops in numpy against open3d.

Both sides place the same masks (the classical segmenter's, computed once) in the world:
mean height of the mask and its ring, plate plane fitted on the ring (rings drawn on
bounding-box crops on both sides). The baseline back-projects the whole frame with open3d
(``PointCloud.create_from_depth_image``, organised) and picks each mask's points from it;
ours is :func:`bt_insert.perception.localisation.detect_holes`, which back-projects only
each mask's bounding box and also does more per mask (outline refinement from the image,
convex hull, centroid on the plane, area, theta, world yaw).

Last line: ``detect_ms=... ratio_vs_open3d=...`` (ours / baseline; below 1 is faster).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np
import open3d as o3d

from bt_insert.cell import CameraIntrinsics, RGBDFrame
from bt_insert.config import DetectionConfig
from bt_insert.geometry import invert, tool_down_pose
from bt_insert.perception.backprojection import mask_bbox
from bt_insert.perception.localisation import detect_holes
from bt_insert.perception.masks import ring_around
from bt_insert.perception.planes import fit_plane
from bt_insert.perception.segmentation import ClassicalSegmenter
from bt_insert.sim.noise import NoiseProfile
from bt_insert.sim.renderer import render
from bt_insert.sim.scene import load_scene

REPEATS = 15


class CachedMasks:
    """Returns masks computed beforehand, so only localisation is timed."""

    def __init__(self, masks: list[np.ndarray]) -> None:
        self._masks = masks

    def segment(self, frame: RGBDFrame) -> list[np.ndarray]:
        return self._masks


def median_ms(run: Callable[[], object]) -> float:
    run()  # warm-up
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        run()
        times.append((time.perf_counter() - start) * 1000.0)
    return statistics.median(times)


def open3d_localise(frame: RGBDFrame, masks: list[np.ndarray], config: DetectionConfig) -> list:
    """The baseline: full-frame open3d back-projection, then the same per-mask steps."""
    intr = frame.intrinsics
    pinhole = o3d.camera.PinholeCameraIntrinsic(
        intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy
    )
    cloud = o3d.geometry.PointCloud.create_from_depth_image(
        o3d.geometry.Image(frame.depth_mm),
        pinhole,
        extrinsic=invert(frame.T_world_camera),  # open3d's extrinsic maps world to camera
        depth_scale=1.0,
        depth_trunc=1.0e5,
        project_valid_depth_only=False,
    )
    points = np.asarray(cloud.points).reshape(intr.height, intr.width, 3)
    valid = frame.depth_mm > 0
    ring_px = max(2, round(config.ring_width_mm * intr.fx / float(np.median(frame.depth_mm[valid]))))
    out = []
    for mask in masks:
        box = mask_bbox(mask).grown(ring_px + 2, intr.width, intr.height)
        region, ok, near = mask[box.slices], valid[box.slices], points[box.slices]
        inside = near[region & ok]
        around = near[ring_around(region, 1, ring_px) & ok]
        if len(around) < 12:
            continue
        height = float(np.mean(np.concatenate([inside[:, 2], around[:, 2]])))
        plane, _ = fit_plane(around, config.plane_distance_mm)
        out.append((height, plane))
    return out


def main() -> None:
    config = DetectionConfig()
    scene = load_scene("nuc-backpanel", seed=0, randomize=False)
    intr = CameraIntrinsics.d435_1280x720()
    centre = scene.plate.T_world_plate[:3, 3]
    T_tool_camera = np.array(
        [[1.0, 0.0, 0.0, -60.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -80.0], [0, 0, 0, 1.0]]
    )
    T = tool_down_pose(centre[0] + 60.0, centre[1], 420.0) @ T_tool_camera
    rendered = render(
        scene, intr, T, noise=NoiseProfile.from_name("realistic"), rng=np.random.default_rng(0)
    )
    frame = RGBDFrame(rendered.rgb, rendered.depth_mm, intr, T)
    segmenter = ClassicalSegmenter(config)
    masks = segmenter.segment(frame)
    cached = CachedMasks(masks)
    candidates = detect_holes(frame, cached, config)
    print(f"frame={intr.width}x{intr.height} masks={len(masks)} candidates={len(candidates)}")

    segment_ms = median_ms(lambda: segmenter.segment(frame))
    ours_ms = median_ms(lambda: detect_holes(frame, cached, config))
    baseline_ms = median_ms(lambda: open3d_localise(frame, masks, config))
    full_frame_ms = median_ms(
        lambda: o3d.geometry.PointCloud.create_from_depth_image(
            o3d.geometry.Image(frame.depth_mm),
            o3d.camera.PinholeCameraIntrinsic(
                intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy
            ),
            depth_scale=1.0,
            depth_trunc=1.0e5,
        )
    )
    print(f"segment_ms={segment_ms:.2f} (classical segmenter, not part of the comparison)")
    print(f"open3d_full_frame_backprojection_ms={full_frame_ms:.2f}")
    print(f"open3d_localise_ms={baseline_ms:.2f}")
    print(f"detect_ms={ours_ms:.2f} ratio_vs_open3d={ours_ms / baseline_ms:.3f}")


if __name__ == "__main__":
    main()
