"""Images per run: views/ holds exactly what the scorer saw, overview.png shows the run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from episodes import WrongYawRun

from bt_insert.config import YAW_CANDIDATE_COUNTS
from bt_insert.status.overview import annotate_overview


def _rgb(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None, path
    return image[..., ::-1]


def test_views_hold_the_exact_scorer_inputs_and_the_overview_shows_every_attempt(
    wrong_yaw_run: WrongYawRun,
) -> None:
    config, result, out = wrong_yaw_run.config, wrong_yaw_run.result, wrong_yaw_run.out
    index = json.loads((out / "views" / "index.json").read_text())
    assert [call["query"] for call in index["calls"]] == ["holes", "rotations"]
    assert len(index["calls"][1]["answers"]) == YAW_CANDIDATE_COUNTS[config.scoring.yaw_candidates]
    for call, images in zip(index["calls"], wrong_yaw_run.scorer_inputs, strict=True):
        folder = out / "views" / call["folder"]
        names = ["peg_cross.png", "peg_angled.png"]
        for k in range(len(call["answers"])):
            names += [f"{k:02d}_cross.png", f"{k:02d}_angled.png"]
        assert sorted(p.name for p in folder.iterdir()) == sorted(names)
        for name, image in zip(names, images, strict=True):
            assert np.array_equal(_rgb(folder / name), image), name
    # The overview on file is the annotation of what the run found and did.
    assert len(result.attempts) == 2
    written = _rgb(out / "overview.png")
    assert written.shape[1] > 1000 and written.shape[0] > 300
    red, green = np.array([230, 50, 40]), np.array([40, 200, 40])
    assert (np.abs(written.astype(int) - red).sum(axis=2) == 0).any()  # the failed attempt
    assert (np.abs(written.astype(int) - green).sum(axis=2) == 0).any()  # chosen, inserted


def _grey_overview() -> tuple[Any, Any]:
    """A grey overview from 0.5 m straight above the origin, and one hole there."""
    from bt_insert.cell import CameraIntrinsics, RGBDFrame
    from bt_insert.geometry import look_at

    frame = RGBDFrame(
        rgb=np.full((720, 1280, 3), 128, np.uint8),
        depth_mm=np.full((720, 1280), 500, np.uint16),
        intrinsics=CameraIntrinsics.d435_1280x720(),
        T_world_camera=look_at([0.0, 0.0, 500.0], [0.0, 0.0, 0.0]),
    )

    class Hole:
        index = 0
        mask = np.zeros((720, 1280), bool)
        mask[350:370, 620:660] = True
        centroid_world = np.array([0.0, 0.0, 0.0])

    return frame, Hole()


def test_annotation_marks_only_what_it_is_given() -> None:
    frame, hole = _grey_overview()
    plain = annotate_overview(frame, [hole])
    yellow = np.array([250, 210, 0])
    assert (np.abs(plain.astype(int) - yellow).sum(axis=2) == 0).any()
    assert not (np.abs(plain.astype(int) - np.array([230, 50, 40])).sum(axis=2) == 0).any()


def test_attempts_show_the_belief_before_in_orange_and_after_in_cyan() -> None:
    from bt_insert.belief import HoleBelief
    from bt_insert.records import AttemptRecord

    frame, hole = _grey_overview()
    prior = HoleBelief.gaussian((0.0, 0.0), 2.4, 0.2)
    attempt = AttemptRecord(
        hole_rank=0,
        hole_index=0,
        yaw_rank=0,
        world_yaw=0.0,
        target_xyz=(0.0, 0.0, 0.0),
        outcome="spiral",
        belief_before=prior.estimate(),
        belief_after=prior.searched((0.0, 0.0), 5.0, 0.5, 0.7).estimate(),
    )
    orange, cyan = np.array([255, 140, 0]), np.array([0, 200, 230])
    plain = annotate_overview(frame, [hole]).astype(int)
    drawn = annotate_overview(frame, [hole], attempts=[attempt]).astype(int)
    for colour in (orange, cyan):
        assert not (np.abs(plain - colour).sum(axis=2) == 0).any()
        assert (np.abs(drawn - colour).sum(axis=2) == 0).any()
