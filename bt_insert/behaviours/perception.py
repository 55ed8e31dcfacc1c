"""Perception behaviours: the overview, hole detection and the per-hole views."""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass

import numpy as np
from py_trees.common import Status

from bt_insert import blackboard
from bt_insert.behaviours.base import MotionBehaviour, WorkerBehaviour
from bt_insert.cell import Camera, CaptureRegion, RGBDFrame
from bt_insert.config import Config
from bt_insert.errors import DeviceError, InputError
from bt_insert.geometry import FloatArray, compose, invert
from bt_insert.motion.control_loop import MotionHandle
from bt_insert.motion.primitives import MoveTo, Primitive, transit_floor_z_mm
from bt_insert.perception.in_hand import estimate_in_hand_pose
from bt_insert.perception.localisation import HoleCandidate, detect_holes
from bt_insert.perception.view_capture import (
    angled_view_pose,
    crop_hole_view,
    cross_view_camera_pose,
    cross_view_pose,
    hole_view_region,
    peg_views_from_files,
    peg_views_from_frames,
)
from bt_insert.views import View, ViewKind, ViewPair


def overview_tool_pose(config: Config, T_tool_camera: FloatArray) -> FloatArray:
    """Tool pose that puts the camera straight above the work area, image up = world +y.

    Args:
        config: Full configuration (``detection.overview_xy_mm``, ``overview_height_mm``).
        T_tool_camera: Hand-eye transform.

    Returns:
        ``T_world_tool``.
    """
    x, y = config.detection.overview_xy_mm
    table = np.array([x, y, 0.0])
    return compose(
        cross_view_camera_pose(table, config.detection.overview_height_mm), invert(T_tool_camera)
    )


class MoveToOverview(MotionBehaviour):
    """Moves the wrist camera to the overview pose above the table."""

    def __init__(self, name: str = "Move To Overview") -> None:
        super().__init__(name)

    def make_primitive(self) -> Primitive:
        """A MoveTo towards the overview pose."""
        config = self.context.config
        return MoveTo(overview_tool_pose(config, self.context.cell.T_tool_camera), config)


def capture_frame(camera: Camera, region: CaptureRegion | None = None) -> RGBDFrame:
    """One capture of a live camera, validated.

    A frame the camera delivers is the device's output, not the user's: a frame that
    fails :meth:`RGBDFrame.check` (no valid depth pixel, wrong sizes) means the camera
    failed, and the episode ends as a device fault, not as a failed insertion.

    Args:
        camera: The camera.
        region: What the caller needs of the frame.

    Returns:
        The frame.

    Raises:
        DeviceError: If the frame is unusable.
    """
    frame = camera.capture(region)
    try:
        return frame.check()
    except InputError as error:
        raise DeviceError(f"camera delivered an unusable frame: {error}") from error


Detection = tuple[RGBDFrame, list[HoleCandidate]]
"""The overview frame and the candidates found in it."""


class DetectHoles(WorkerBehaviour[Detection]):
    """Captures the overview and detects candidate holes in it (on the worker)."""

    def __init__(self, name: str = "Detect Holes") -> None:
        super().__init__(name)
        self.board = blackboard.attach(self, write=("overview", "candidates"))

    def prepare(self) -> Callable[[], Detection]:
        """Captures and detects with the cell's camera and the configured segmenter."""
        context = self.context
        camera, segmenter, config = context.cell.camera, context.segmenter, context.config.detection

        def job() -> Detection:
            frame = capture_frame(camera)
            return frame, detect_holes(frame, segmenter, config)

        return job

    def on_result(self, result: Detection) -> Status:
        """Stores the frame and candidates; fails when nothing was found."""
        frame, candidates = result
        self.board.overview = frame
        self.board.candidates = candidates
        if not candidates:
            self.feedback_message = "no hole candidates above the height threshold"
            return Status.FAILURE
        self.feedback_message = f"{len(candidates)} candidate holes"
        return Status.SUCCESS


@dataclass(frozen=True)
class _ViewStep:
    candidate: int
    kind: ViewKind
    pose: FloatArray


class CaptureViews(MotionBehaviour):
    """Takes the cross-sectional and angled views of every candidate, then the peg's views.

    For each candidate it moves the camera over the hole (a MoveTo in the control loop),
    captures and crops on the worker, then moves on. Peg views come from the peg camera
    or from the files named in ``views.peg``; the peg camera's cross view also gives the
    in-hand estimate (``in_hand``), which files cannot (they carry no camera pose).
    """

    def __init__(self, name: str = "Capture Views") -> None:
        super().__init__(name)
        self.board = blackboard.attach(
            self, read=("candidates",), write=("hole_views", "peg_views", "in_hand")
        )
        self._steps: list[_ViewStep] = []
        self._views: dict[tuple[int, str], View] = {}
        self._capture: Future[View] | None = None

    def initialise(self) -> None:
        """Plans the view poses and starts the first move."""
        config, hand_eye = self.context.config, self.context.cell.T_tool_camera
        self._steps = []
        self._views = {}
        self._capture = None
        candidates = self.board.candidates
        if not candidates:
            raise InputError("no hole candidates to take views of")
        for index, candidate in enumerate(candidates):
            self._steps.append(
                _ViewStep(index, "cross", cross_view_pose(candidate, config, hand_eye))
            )
            self._steps.append(
                _ViewStep(index, "angled", angled_view_pose(candidate, config, hand_eye))
            )
        super().initialise()

    def make_primitive(self) -> Primitive:
        """A MoveTo to the next view pose, at transit speed while it stays clear of the plate."""
        config = self.context.config
        floor = transit_floor_z_mm(
            (float(c.centroid_world[2]) for c in self.board.candidates), config.insertion
        )
        return MoveTo(self._steps[0].pose, config, transit_floor_z_mm=floor)

    def update(self) -> Status:
        """Moves, captures, crops; repeats until every view is taken."""
        if self._capture is not None:
            if not self._capture.done():
                return Status.RUNNING
            step = self._steps.pop(0)
            self._views[(step.candidate, step.kind)] = self._capture.result()
            self._capture = None
            if not self._steps:
                return self._finish()
            super().initialise()
            return Status.RUNNING
        status = super().update()
        if status != Status.SUCCESS:
            return status
        self._capture = self._start_capture(self._steps[0])
        self.feedback_message = (
            f"capturing {self._steps[0].kind} view of candidate {self._steps[0].candidate}"
        )
        return Status.RUNNING

    def _start_capture(self, step: _ViewStep) -> Future[View]:
        camera, config = self.context.cell.camera, self.context.config
        candidate = self.board.candidates[step.candidate]

        region = hole_view_region(candidate.centroid_world, config, candidate.size_mm)

        def job() -> View:
            frame = capture_frame(camera, region)
            return crop_hole_view(
                frame, candidate.centroid_world, step.kind, config, candidate.size_mm
            )

        return self.context.worker.submit(job)

    def _finish(self) -> Status:
        config = self.context.config
        peg_config = config.views.peg
        in_hand = None
        if peg_config.source == "files":
            peg = peg_views_from_files(*peg_config.image_paths())
            note = "no in-hand estimate: peg views from files carry no camera pose"
        else:
            camera = self.context.cell.peg_camera
            if camera is None:
                raise InputError("views.peg.source: 'camera' but the cell has no peg camera")
            cross = camera.capture_cross()
            angled = camera.capture_angled(config.views.angled_view_deg)
            peg = peg_views_from_frames(cross, angled, config)
            in_hand = estimate_in_hand_pose(cross)
            note = f"peg {in_hand.offset_mm[0]:+.2f} {in_hand.offset_mm[1]:+.2f} mm" + (
                f" {math.degrees(in_hand.yaw_rad):+.2f} deg in hand"
                if in_hand.yaw_measured
                else " in hand (no yaw: no principal axis)"
            )
        count = len(self.board.candidates)
        self.board.hole_views = [
            ViewPair(self._views[(i, "cross")], self._views[(i, "angled")]) for i in range(count)
        ]
        self.board.peg_views = peg
        self.board.in_hand = in_hand
        self.feedback_message = f"views of {count} holes and the peg; {note}"
        return Status.SUCCESS

    def progress(self, handle: MotionHandle) -> str:
        """Feedback while moving."""
        step = self._steps[0]
        return f"moving to the {step.kind} view of candidate {step.candidate}"

    def terminate(self, new_status: Status) -> None:
        """Cancels the move or the capture if either is still going."""
        if self._capture is not None and not self._capture.done():
            self._capture.cancel()
        super().terminate(new_status)
