"""Instance segmentation of the overview image into candidate hole masks.

Three segmenters share the :class:`Segmenter` protocol:

* :class:`ClassicalSegmenter` (default, no weights): dominant planes of the depth image,
  pixels below a plane or without depth that the plane surrounds, connected components,
  metric size filter.
* :class:`FastSAMSegmenter`: FastSAM through ``ultralytics`` (optional extra
  ``bt-insert[fastsam]``, AGPL-3.0), weights only from an existing absolute path.
* :class:`SAMSegmenter`: SAM through the transformers ``mask-generation`` pipeline from a
  local model directory (permissive licences).

Learned segmenters return every object they see; :func:`detect_holes
<bt_insert.perception.localisation.detect_holes>` filters them by height and size.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np
from numpy.typing import NDArray

from bt_insert.cell import CameraIntrinsics, RGBDFrame
from bt_insert.config import DetectionConfig
from bt_insert.errors import ConfigError, InputError
from bt_insert.perception.backprojection import pixel_rays
from bt_insert.perception.masks import close_mask, dilate_mask, fill_holes, remove_specks
from bt_insert.perception.planes import Plane, fit_plane

Mask = NDArray[np.bool_]

_SPECK_PX = 5
"""Connected groups of fewer pixels are sensor specks, not openings."""


@runtime_checkable
class Segmenter(Protocol):
    """Splits an RGB-D frame into instance masks."""

    def segment(self, frame: RGBDFrame) -> list[Mask]:
        """Instance masks of ``frame``, each an (H, W) bool array."""
        ...


def _ray_grid(intrinsics: CameraIntrinsics) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    # Ray x and y components per column and per row: a ray is (qx[u], qy[v], 1).
    u = np.arange(intrinsics.width, dtype=np.float32)
    v = np.arange(intrinsics.height, dtype=np.float32)
    return (u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy


class ClassicalSegmenter:
    """Holes as regions below a fitted surface, or without depth, that the surface encloses.

    Args:
        config: Detection settings (plane inlier distance, depth below the plate that
            marks a hole, area limits, ring width).
        max_planes: Planes fitted in turn (table, plate, clutter tops).
        sample_stride: Pixel stride of the samples used to fit the planes.
        min_plane_fraction: A plane must hold this fraction of the samples.
        min_ring_support: Fraction of the ring around a region that must lie on the
            surface; rejects gaps between two surfaces (occlusion shadows).
        merge_gap_mm: Parts of one opening closer than this are merged (an internal
            feature nearly flush with the plate, such as the USB-A tongue, splits the
            opening's depth into strips).
    """

    def __init__(
        self,
        config: DetectionConfig,
        max_planes: int = 4,
        sample_stride: int = 8,
        min_plane_fraction: float = 0.01,
        min_ring_support: float = 0.6,
        merge_gap_mm: float = 1.0,
    ) -> None:
        self._config = config
        self._max_planes = max_planes
        self._stride = sample_stride
        self._min_plane_fraction = min_plane_fraction
        self._min_ring_support = min_ring_support
        self._merge_gap_mm = merge_gap_mm

    def fit_planes(self, frame: RGBDFrame) -> list[Plane]:
        """Dominant planes of the depth image in the camera frame, normals towards the camera.

        Args:
            frame: A checked frame.

        Returns:
            Planes, largest first.
        """
        s = self._stride
        depth = frame.depth_mm[::s, ::s].astype(np.float64)
        rows, cols = np.nonzero(depth > 0)
        z = depth[rows, cols]
        points = pixel_rays(cols * s, rows * s, frame.intrinsics) * z[:, None]
        minimum = max(50, int(self._min_plane_fraction * len(points)))
        planes: list[Plane] = []
        for index in range(self._max_planes):
            if len(points) < minimum:
                break
            plane, inliers = fit_plane(points, self._config.plane_distance_mm, seed=index)
            if len(inliers) < minimum:
                break
            planes.append(plane if plane.offset > 0 else Plane(-plane.normal, -plane.offset))
            near = np.abs(plane.signed_distance(points)) <= 2.0 * self._config.plane_distance_mm
            points = points[~near]
        return planes

    def segment(self, frame: RGBDFrame) -> list[Mask]:
        """Hole masks of the frame.

        Args:
            frame: The overview RGB-D frame.

        Returns:
            One (H, W) bool mask per hole opening.

        Raises:
            InputError: If the frame is invalid.
        """
        frame.check()
        intr = frame.intrinsics
        qx, qy = _ray_grid(intr)
        depth = frame.depth_mm.astype(np.float32)
        valid = depth > 0
        claimed = np.zeros(depth.shape, dtype=bool)
        # Merging distance in pixels at the typical depth of the frame.
        merge_px = round(self._merge_gap_mm * intr.fx / float(np.median(depth[valid])) / 2.0)
        masks: list[Mask] = []
        for plane in self.fit_planes(frame):
            nx, ny, nz = (float(c) for c in plane.normal)
            n_dot_q = nx * qx[None, :] + ny * qy[:, None] + nz
            height = depth * n_dot_q + plane.offset  # above the plane = towards the camera
            inlier = valid & (np.abs(height) <= self._config.plane_distance_mm)
            surface = close_mask(inlier, 1)
            footprint = fill_holes(surface)
            below = remove_specks(valid & (height < -self._config.below_plane_mm), _SPECK_PX)
            candidates = footprint & (below | ~valid) & ~claimed
            candidates = close_mask(candidates, merge_px) & footprint
            # Footprint of one pixel on the plane: Z^2 / (fx fy |n.q|) with Z the plane depth.
            with np.errstate(divide="ignore", invalid="ignore"):
                plane_depth = -plane.offset / n_dot_q
                pixel_area = plane_depth**2 / (intr.fx * intr.fy * np.abs(n_dot_q))
            for mask in self._components(candidates, surface, pixel_area):
                claimed |= mask
                masks.append(mask)
        return masks

    def _components(
        self,
        candidates: Mask,
        surface: Mask,
        pixel_area: NDArray[np.floating[Any]],
    ) -> list[Mask]:
        count, labels, stats, _ = cv2.connectedComponentsWithStats(
            candidates.astype(np.uint8), connectivity=8
        )
        h, w = candidates.shape
        out: list[Mask] = []
        for label in range(1, count):
            x, y, bw, bh, n = (int(v) for v in stats[label])
            if n < _SPECK_PX:
                continue
            y0, y1, x0, x1 = y, y + bh, x, x + bw
            region = labels[y0:y1, x0:x1] == label
            area = float(np.sum(pixel_area[y0:y1, x0:x1][region]))
            if not self._config.min_hole_area_mm2 <= area <= self._config.max_hole_area_mm2:
                continue
            mm_per_px = float(np.sqrt(np.median(pixel_area[y0:y1, x0:x1][region])))
            ring_px = max(2, round(self._config.ring_width_mm / mm_per_px))
            gy0, gy1 = max(0, y0 - ring_px), min(h, y1 + ring_px)
            gx0, gx1 = max(0, x0 - ring_px), min(w, x1 + ring_px)
            grown = np.zeros((gy1 - gy0, gx1 - gx0), dtype=bool)
            grown[y0 - gy0 : y1 - gy0, x0 - gx0 : x1 - gx0] = region
            grown = fill_holes(grown)
            ring = dilate_mask(grown, ring_px) & ~grown
            support = float(np.mean(surface[gy0:gy1, gx0:gx1][ring])) if ring.any() else 0.0
            if support < self._min_ring_support:
                continue
            mask = np.zeros((h, w), dtype=bool)
            mask[gy0:gy1, gx0:gx1] = grown
            out.append(mask)
        return out


def _require_absolute_file(path: Path, what: str) -> Path:
    if not path.is_absolute():
        raise InputError(f"{what}: weights path must be absolute (never downloaded), got {path}")
    if not path.is_file():
        raise InputError(f"{what}: weights file not found: {path}")
    return path


class FastSAMSegmenter:
    """FastSAM "segment everything" through ultralytics (optional, AGPL-3.0).

    ultralytics downloads weights when given a bare name; this class only accepts an
    existing absolute file and sets ``YOLO_OFFLINE=1`` before the import.

    Args:
        weights: Absolute path of an existing FastSAM ``.pt`` file.
        confidence: Minimum mask confidence.
        iou: IoU threshold of the non-maximum suppression.
        image_size: Inference size in pixels.
        device: Torch device.

    Raises:
        InputError: If the file does not exist, the path is relative, or ultralytics is
            not installed.
    """

    def __init__(
        self,
        weights: Path,
        confidence: float = 0.4,
        iou: float = 0.9,
        image_size: int = 1024,
        device: str = "cpu",
    ) -> None:
        self._weights = _require_absolute_file(Path(weights), "FastSAM")
        os.environ["YOLO_OFFLINE"] = "1"
        try:
            from ultralytics import FastSAM
        except ImportError:
            raise InputError(
                "FastSAM needs the optional ultralytics package, licensed AGPL-3.0: "
                "pip install 'bt-insert[fastsam]'"
            ) from None
        self._model = FastSAM(str(self._weights))
        self._kwargs: dict[str, Any] = {
            "retina_masks": True,
            "conf": confidence,
            "iou": iou,
            "imgsz": image_size,
            "device": device,
            "verbose": False,
        }

    def segment(self, frame: RGBDFrame) -> list[Mask]:
        """Every mask FastSAM finds in the RGB image, at full resolution.

        Args:
            frame: The overview frame.

        Returns:
            (H, W) bool masks.

        Raises:
            InputError: If the frame is invalid.
        """
        frame.check()
        bgr = np.ascontiguousarray(frame.rgb[:, :, ::-1])  # ultralytics reads arrays as BGR
        results = self._model(bgr, **self._kwargs)
        if not results or results[0].masks is None:
            return []
        data = results[0].masks.data.cpu().numpy() > 0.5
        return [m for m in data if m.shape == frame.depth_mm.shape]


class SAMSegmenter:
    """SAM automatic mask generation through transformers, from a local directory.

    Args:
        model_dir: Directory holding a saved SAM model and processor.
        points_per_batch: Prompt points processed per forward pass.
        device: Torch device.

    Raises:
        InputError: If the directory does not exist or does not load, or torchvision
            (needed by the pipeline's post-processing) is missing.
    """

    def __init__(self, model_dir: Path, points_per_batch: int = 64, device: str = "cpu") -> None:
        directory = Path(model_dir)
        if not directory.is_dir():
            raise InputError(f"SAM: model directory not found: {directory}")
        if not (directory / "config.json").is_file():
            raise InputError(f"SAM: cannot load a model from {directory}: no config.json in it")
        # transformers' mask generation post-processing (box NMS) runs on torchvision.
        if importlib.util.find_spec("torchvision") is None:
            raise InputError(
                "SAM: transformers' mask-generation pipeline needs torchvision: "
                "pip install torchvision (the build matching the installed torch)"
            )
        from transformers import pipeline

        try:
            self._pipe = pipeline(
                "mask-generation",
                model=str(directory),
                device=device,
                local_files_only=True,
                model_kwargs={"use_safetensors": True},
            )
        except (OSError, ValueError) as error:
            raise InputError(f"SAM: cannot load a model from {directory}: {error}") from None
        self._points_per_batch = points_per_batch

    def segment(self, frame: RGBDFrame) -> list[Mask]:
        """Every mask SAM generates on the RGB image.

        Args:
            frame: The overview frame.

        Returns:
            (H, W) bool masks.

        Raises:
            InputError: If the frame is invalid.
        """
        from PIL import Image

        frame.check()
        output = self._pipe(Image.fromarray(frame.rgb), points_per_batch=self._points_per_batch)
        return [np.asarray(m, dtype=bool) for m in output["masks"]]


def build_segmenter(config: DetectionConfig) -> Segmenter:
    """The segmenter named by ``detection.segmenter``.

    Args:
        config: The detection section.

    Returns:
        A ready segmenter.

    Raises:
        ConfigError: If a learned segmenter is chosen without ``detection.weights``.
        InputError: If its weights are missing or its package is not installed.
    """
    if config.segmenter == "classical":
        return ClassicalSegmenter(config)
    if config.weights is None:
        raise ConfigError(f"detection.weights: required by segmenter '{config.segmenter}'")
    if config.segmenter == "fastsam":
        return FastSAMSegmenter(config.weights)
    return SAMSegmenter(config.weights)
