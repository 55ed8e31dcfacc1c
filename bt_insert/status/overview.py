"""The annotated overview: what the run perceived and what it tried, on the overview image.

Drawn on the overview RGB frame the holes were detected in:

* every candidate's outline, with its detection index, its rank and the scorer's answer
  (``#2 r1 yes 0.93``); the chosen hole (the one the peg went into, else the best ranked)
  thick and green;
* each yaw hypothesis of a hole as an arrow from the hole centre along the world yaw,
  projected through the overview camera, labelled with its rank;
* each attempt's target as a marker with its number and outcome (green inserted, red
  failed), so retries and their order are visible, with the 2-sigma ellipse of the hole's
  belief before the attempt (orange) and after its evidence (cyan).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from bt_insert.cell import RGBDFrame
from bt_insert.errors import InputError
from bt_insert.geometry import invert
from bt_insert.output_dir import write_bytes
from bt_insert.records import AttemptRecord, YawHypothesis

_GREEN = (40, 200, 40)
_RED = (230, 50, 40)
_YELLOW = (250, 210, 0)
_CYAN = (0, 200, 230)
_WHITE = (255, 255, 255)
_ORANGE = (255, 140, 0)
_ARROW_MM = 12.0


def write_rgb_png(path: Path, rgb: NDArray[np.uint8]) -> None:
    """Writes an RGB image as PNG.

    Args:
        path: Target file.
        rgb: (H, W, 3) uint8, RGB order.

    Raises:
        InputError: If the file cannot be written.
    """
    ok, encoded = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise InputError(f"{path}: cannot encode image")
    # Atomic, and a symbolic link planted under the name is replaced, not followed.
    write_bytes(path, encoded.tobytes())


def project_world(frame: RGBDFrame, points_world: NDArray[np.float64]) -> NDArray[np.float64]:
    """Pixel coordinates of world points in a frame.

    Args:
        frame: The capture (intrinsics and camera pose).
        points_world: (N, 3) world points, mm.

    Returns:
        (N, 2) pixel (x, y); NaN for points behind the camera.
    """
    T_camera_world = invert(frame.T_world_camera)
    points = np.asarray(points_world, dtype=float).reshape(-1, 3)
    camera = points @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
    pixels = np.full((len(points), 2), np.nan)
    ahead = camera[:, 2] > 1e-6
    k = frame.intrinsics
    pixels[ahead, 0] = k.fx * camera[ahead, 0] / camera[ahead, 2] + k.cx
    pixels[ahead, 1] = k.fy * camera[ahead, 1] / camera[ahead, 2] + k.cy
    return pixels


_FONT = cv2.FONT_HERSHEY_SIMPLEX
_LEGEND_WIDTH = 420
_CROP_WIDTH = 960
_ARROW_PX = 46


def _label(image: NDArray[np.uint8], text: str, at: tuple[int, int], colour: Any) -> None:
    (width, height), base = cv2.getTextSize(text, _FONT, 0.55, 1)
    x = int(np.clip(at[0], 0, max(0, image.shape[1] - width)))
    y = int(np.clip(at[1], height + 2, image.shape[0] - base))
    cv2.rectangle(image, (x - 2, y - height - 2), (x + width + 2, y + base), (0, 0, 0), -1)
    cv2.putText(image, text, (x, y), _FONT, 0.55, colour, 1, cv2.LINE_AA)


def _crop_box(
    shape: tuple[int, ...], masks: Sequence[NDArray[np.bool_]]
) -> tuple[int, int, int, int]:
    """Box around every mask with a margin of half their extent (at least 60 px)."""
    height, width = shape[:2]
    boxes = [np.nonzero(m) for m in masks]
    boxes = [(r, c) for r, c in boxes if r.size]
    if not boxes:
        return 0, 0, width, height
    top = min(int(r.min()) for r, _ in boxes)
    bottom = max(int(r.max()) for r, _ in boxes) + 1
    left = min(int(c.min()) for _, c in boxes)
    right = max(int(c.max()) for _, c in boxes) + 1
    margin = max(60, (right - left) // 2, (bottom - top) // 2)
    return (
        max(0, left - margin),
        max(0, top - margin),
        min(width, right + margin),
        min(height, bottom + margin),
    )


def annotate_overview(
    frame: RGBDFrame,
    candidates: Sequence[Any],
    *,
    answers: Sequence[Any] = (),
    ranking: Sequence[int] = (),
    yaw_hypotheses: Mapping[int, Sequence[YawHypothesis]] | None = None,
    attempts: Sequence[AttemptRecord] = (),
) -> NDArray[np.uint8]:
    """Draws candidates, ranks, answers, yaw arrows and attempts on the overview.

    The image is cropped to the detected holes and enlarged so small openings stay
    visible; a legend beside it lists each candidate, yaw hypothesis and attempt.

    Args:
        frame: The overview capture the holes were detected in.
        candidates: Detected holes (``mask``, ``centroid_world``, ``index``).
        answers: Scorer answer per candidate (``yes``, ``probability``), if ranked.
        ranking: Candidate indices, best first.
        yaw_hypotheses: Per hole rank, the yaw hypotheses, best first.
        attempts: The attempts, in order.

    Returns:
        The annotated RGB image.
    """
    x0, y0, x1, y1 = _crop_box(frame.rgb.shape, [c.mask for c in candidates])
    scale = float(np.clip(_CROP_WIDTH / max(1, x1 - x0), 1.0, 6.0))
    crop: NDArray[np.uint8] = np.ascontiguousarray(
        cv2.resize(
            np.ascontiguousarray(frame.rgb[y0:y1, x0:x1]),
            (round((x1 - x0) * scale), round((y1 - y0) * scale)),
            interpolation=cv2.INTER_LINEAR,
        ),
        dtype=np.uint8,
    )
    origin = np.array([x0, y0], dtype=float)

    def to_crop(pixels: NDArray[np.float64]) -> NDArray[np.float64]:
        return (pixels - origin) * scale

    legend: list[tuple[str, Any]] = [("candidates (#index rank answer p)", _WHITE)]
    inserted = [a.hole_index for a in attempts if a.outcome == "inserted"]
    chosen = inserted[0] if inserted else (ranking[0] if ranking else None)
    rank_of = {index: rank for rank, index in enumerate(ranking)}
    for candidate in sorted(candidates, key=lambda c: rank_of.get(c.index, len(candidates))):
        mask = np.asarray(candidate.mask, dtype=np.uint8)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        is_chosen = candidate.index == chosen
        colour = _GREEN if is_chosen else _YELLOW
        scaled = [
            to_crop(c.reshape(-1, 2).astype(float)).round().astype(np.int32) for c in contours
        ]
        cv2.polylines(crop, scaled, True, colour, 3 if is_chosen else 2, cv2.LINE_AA)
        text = f"#{candidate.index}"
        if candidate.index in rank_of:
            text += f"  rank {rank_of[candidate.index] + 1}"
        if candidate.index < len(answers):
            answer = answers[candidate.index]
            text += f"  {'yes' if answer.yes else 'no'} {answer.probability:.2f}"
        if is_chosen:
            text += "  chosen"
        legend.append((text, colour))
        rows, cols = np.nonzero(mask)
        if rows.size:
            corner = to_crop(np.array([cols.max() + 1.0, rows.min() - 1.0]))
            _label(crop, f"#{candidate.index}", (int(corner[0]) + 4, int(corner[1])), colour)
    for hole_rank, hypotheses in sorted((yaw_hypotheses or {}).items()):
        if hole_rank >= len(ranking):
            continue
        candidate = next((c for c in candidates if c.index == ranking[hole_rank]), None)
        if candidate is None:
            continue
        legend.append((f"yaw hypotheses of #{candidate.index} (hole rank {hole_rank + 1})", _WHITE))
        centre = np.asarray(candidate.centroid_world, dtype=float)
        for yaw_rank, hypothesis in enumerate(hypotheses):
            tip = centre + _ARROW_MM * np.array(
                [math.cos(hypothesis.world_yaw), math.sin(hypothesis.world_yaw), 0.0]
            )
            start, end = to_crop(project_world(frame, np.vstack([centre, tip])))
            if not (np.all(np.isfinite(start)) and np.all(np.isfinite(end))):
                continue
            direction = (end - start) / max(1e-9, float(np.linalg.norm(end - start)))
            end = start + _ARROW_PX * direction
            colour = _CYAN if yaw_rank == 0 else _WHITE
            cv2.arrowedLine(
                crop,
                (round(start[0]), round(start[1])),
                (round(end[0]), round(end[1])),
                colour,
                2,
                cv2.LINE_AA,
                tipLength=0.25,
            )
            _label(crop, f"y{yaw_rank + 1}", (round(end[0]) + 3, round(end[1]) + 5), colour)
            legend.append(
                (
                    f"  y{yaw_rank + 1}: {math.degrees(hypothesis.world_yaw):.1f} deg "
                    f"({'yes' if hypothesis.yes else 'no'} {hypothesis.probability:.2f})",
                    colour,
                )
            )
    if attempts:
        legend.append(("attempts", _WHITE))
    for number, attempt in enumerate(attempts, start=1):
        pixel = to_crop(project_world(frame, np.asarray([attempt.target_xyz], dtype=float)))[0]
        colour = _GREEN if attempt.outcome == "inserted" else _RED
        legend.append(
            (
                f"  A{number}: #{attempt.hole_index} y{attempt.yaw_rank + 1} {attempt.outcome}",
                colour,
            )
        )
        for belief, shade in ((attempt.belief_before, _ORANGE), (attempt.belief_after, _CYAN)):
            if belief is None:
                continue
            ring = belief.ellipse_xy(2.0)
            world = np.column_stack([ring, np.full(len(ring), attempt.target_xyz[2])])
            outline = to_crop(project_world(frame, world))
            if np.all(np.isfinite(outline)):
                cv2.polylines(crop, [outline.round().astype(np.int32)], True, shade, 2, cv2.LINE_AA)
        if not np.all(np.isfinite(pixel)):
            continue
        at = (round(pixel[0]), round(pixel[1]))
        cv2.drawMarker(crop, at, colour, cv2.MARKER_TILTED_CROSS, 16, 2, cv2.LINE_AA)
        _label(crop, f"A{number}", (at[0] - 10, at[1] + 22 + 16 * (number - 1)), colour)
    panel_height = max(crop.shape[0], 30 + 24 * len(legend))
    canvas = np.full((panel_height, crop.shape[1] + _LEGEND_WIDTH, 3), 24, dtype=np.uint8)
    canvas[: crop.shape[0], : crop.shape[1]] = crop
    for row, (text, colour) in enumerate(legend):
        cv2.putText(
            canvas,
            text,
            (crop.shape[1] + 14, 28 + 24 * row),
            _FONT,
            0.55,
            colour,
            1,
            cv2.LINE_AA,
        )
    return canvas
