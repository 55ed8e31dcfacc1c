"""MCAP recording of a run, in Foxglove's message schemas (``run --record run.mcap``).

Topics (log time: the cell clock since the start, placed after the wall-clock time the
recording began, in ns):

============================  =====================================  =======================
topic                         schema                                 when
============================  =====================================  =======================
``/tree``                     JSON: the py_trees_js snapshot         every tick-log line
``/ft/wrench``                JSON: force, torque, overload          every sensor sample
``/tool/commanded``           ``foxglove.PoseInFrame``               every control cycle
``/tool/measured``            ``foxglove.PoseInFrame``               every control cycle
``/tf``                       ``foxglove.FrameTransform``            world to tool, per cycle
``/camera/image``             ``foxglove.CompressedImage`` (JPEG)    every capture
``/camera/calibration``       ``foxglove.CameraCalibration``         with every capture
``/camera/pose``              ``foxglove.FrameTransform``            world to camera, per capture
``/holes``                    ``foxglove.SceneUpdate``               detection, ranking
============================  =====================================  =======================

Poses are in millimetres as everywhere in bt_insert; Foxglove's 3D panel expects metres,
so ``/tf`` and ``/camera/pose`` and the hole markers are converted to metres.
The recorder wraps the cell's robot and camera for the episode (so it sees every
setpoint, measurement and frame the executive uses) and reads the force-torque sensor's
sample history after every tick. Needs the ``record`` extra: ``pip install
'bt-insert[record]'`` (``mcap`` and ``foxglove-sdk``).
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import cv2
import numpy as np
from numpy.typing import NDArray

from bt_insert import blackboard
from bt_insert.cell import CameraIntrinsics, CaptureRegion, RGBDFrame, Wrench
from bt_insert.errors import InputError
from bt_insert.geometry import rot_z, rotation_to_quaternion

if TYPE_CHECKING:
    from bt_insert.runner import EpisodeResult, RunningEpisode

WRENCH_SCHEMA = {
    "type": "object",
    "title": "bt_insert.Wrench",
    "description": "One force-torque sample, tool frame",
    "properties": {
        "time_s": {"type": "number", "description": "Cell clock time of reception"},
        "force": {
            "type": "object",
            "properties": {axis: {"type": "number"} for axis in "xyz"},
            "description": "N",
        },
        "torque": {
            "type": "object",
            "properties": {axis: {"type": "number"} for axis in "xyz"},
            "description": "N m",
        },
        "overload": {"type": "array", "items": {"type": "string"}},
    },
}
TREE_SCHEMA = {
    "type": "object",
    "title": "bt_insert.TreeSnapshot",
    "description": "py_trees_js snapshot of the behaviour tree (see bt_insert.status.snapshot)",
    "properties": {
        "tick": {"type": "integer"},
        "time_s": {"type": "number"},
        "root": {"type": "string"},
        "behaviours": {"type": "object"},
        "visited_path": {"type": "array", "items": {"type": "string"}},
        "blackboard": {"type": "object"},
        "activity": {"type": "array", "items": {"type": "string"}},
    },
}
TOPICS = (
    "/tree",
    "/ft/wrench",
    "/tool/commanded",
    "/tool/measured",
    "/tf",
    "/camera/image",
    "/camera/calibration",
    "/camera/pose",
    "/holes",
)


def _foxglove() -> Any:
    try:
        import foxglove
        import foxglove.channels
        import foxglove.messages
    except ImportError:
        raise InputError(
            "--record needs the record extra: pip install 'bt-insert[record]'"
        ) from None
    return foxglove


class McapRecorder:
    """Records one run to an MCAP file (a :class:`bt_insert.runner.RunObserver`).

    Args:
        path: The ``.mcap`` file (overwritten).
        jpeg_quality: Quality of the camera frames.

    Raises:
        InputError: If the extra is missing or the file cannot be created.
    """

    def __init__(self, path: Path, jpeg_quality: int = 90) -> None:
        fox = _foxglove()
        self.path = Path(path)
        self._fox = fox
        self._jpeg_quality = jpeg_quality
        self._context = fox.Context()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = fox.open_mcap(self.path, allow_overwrite=True, context=self._context)
        except Exception as error:  # the SDK raises its own error types
            raise InputError(f"--record {self.path}: cannot create: {error}") from None
        ch, messages = fox.channels, fox.messages
        self._messages = messages
        self._lock = threading.Lock()
        self._tree = fox.Channel(
            "/tree", schema=TREE_SCHEMA, message_encoding="json", context=self._context
        )
        self._wrench = fox.Channel(
            "/ft/wrench", schema=WRENCH_SCHEMA, message_encoding="json", context=self._context
        )
        self._commanded = ch.PoseInFrameChannel("/tool/commanded", context=self._context)
        self._measured = ch.PoseInFrameChannel("/tool/measured", context=self._context)
        self._tf = ch.FrameTransformChannel("/tf", context=self._context)
        self._image = ch.CompressedImageChannel("/camera/image", context=self._context)
        self._calibration = ch.CameraCalibrationChannel(
            "/camera/calibration", context=self._context
        )
        self._camera_pose = ch.FrameTransformChannel("/camera/pose", context=self._context)
        self._holes = ch.SceneUpdateChannel("/holes", context=self._context)
        self.counts = dict.fromkeys(TOPICS, 0)
        self._clock: Callable[[], float] = time.monotonic
        self._clock0 = 0.0
        self._epoch0_ns = time.time_ns()
        self._recorded_sequence = 0
        self._scene_key: tuple[int, int] | None = None
        self._closed = False

    # -- time and counting ------------------------------------------------------------

    def _log_time(self, clock_s: float) -> int:
        return self._epoch0_ns + max(0, round((clock_s - self._clock0) * 1e9))

    def _stamp(self, clock_s: float) -> Any:
        ns = self._log_time(clock_s)
        return self._messages.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)

    def _log(self, topic: str, channel: Any, message: Any, clock_s: float) -> None:
        with self._lock:
            if self._closed:
                return
            channel.log(message, log_time=self._log_time(clock_s))
            self.counts[topic] += 1

    # -- messages ------------------------------------------------------------------------

    def _pose(self, T: NDArray[np.float64], frame: str, clock_s: float, metres: bool) -> Any:
        m = self._messages
        scale = 1e-3 if metres else 1.0
        x, y, z, w = rotation_to_quaternion(np.asarray(T)[:3, :3])
        return m.PoseInFrame(
            timestamp=self._stamp(clock_s),
            frame_id=frame,
            pose=m.Pose(
                position=m.Vector3(x=T[0, 3] * scale, y=T[1, 3] * scale, z=T[2, 3] * scale),
                orientation=m.Quaternion(x=x, y=y, z=z, w=w),
            ),
        )

    def _transform(self, T: NDArray[np.float64], child: str, clock_s: float) -> Any:
        m = self._messages
        x, y, z, w = rotation_to_quaternion(np.asarray(T)[:3, :3])
        return m.FrameTransform(
            timestamp=self._stamp(clock_s),
            parent_frame_id="world",
            child_frame_id=child,
            translation=m.Vector3(x=T[0, 3] * 1e-3, y=T[1, 3] * 1e-3, z=T[2, 3] * 1e-3),
            rotation=m.Quaternion(x=x, y=y, z=z, w=w),
        )

    def record_setpoint(self, T_world_tool: NDArray[np.float64]) -> None:
        """Logs a commanded tool pose (called by the wrapped robot, every cycle)."""
        now = self._clock()
        self._log(
            "/tool/commanded", self._commanded, self._pose(T_world_tool, "world", now, False), now
        )

    def record_measured(self, T_world_tool: NDArray[np.float64]) -> None:
        """Logs a measured tool pose and the world-to-tool transform (every cycle)."""
        now = self._clock()
        self._log(
            "/tool/measured", self._measured, self._pose(T_world_tool, "world", now, False), now
        )
        self._log("/tf", self._tf, self._transform(T_world_tool, "tool", now), now)

    def record_frame(self, frame: RGBDFrame) -> None:
        """Logs a camera frame (JPEG), its calibration and the camera pose."""
        m = self._messages
        ok, jpeg = cv2.imencode(
            ".jpg",
            np.ascontiguousarray(frame.rgb[..., ::-1]),
            [cv2.IMWRITE_JPEG_QUALITY, self._jpeg_quality],
        )
        if not ok:
            return
        stamp = frame.timestamp
        self._log(
            "/camera/image",
            self._image,
            m.CompressedImage(
                timestamp=self._stamp(stamp), frame_id="camera", data=jpeg.tobytes(), format="jpeg"
            ),
            stamp,
        )
        self._log(
            "/camera/calibration",
            self._calibration,
            _calibration(m, frame.intrinsics, self._stamp(stamp)),
            stamp,
        )
        self._log(
            "/camera/pose",
            self._camera_pose,
            self._transform(frame.T_world_camera, "camera", stamp),
            stamp,
        )

    def record_wrench(self, wrench: Wrench) -> None:
        """Logs one force-torque sample."""
        force, torque = wrench.force, wrench.torque
        message = {
            "time_s": wrench.timestamp,
            "force": {"x": float(force[0]), "y": float(force[1]), "z": float(force[2])},
            "torque": {"x": float(torque[0]), "y": float(torque[1]), "z": float(torque[2])},
            "overload": list(wrench.overload),
        }
        self._log("/ft/wrench", self._wrench, json.dumps(message).encode(), wrench.timestamp)

    def record_snapshot(self, _line: str, snapshot: dict[str, Any]) -> None:
        """Logs a tree snapshot (a tick-log listener)."""
        self._log("/tree", self._tree, json.dumps(snapshot).encode(), float(snapshot["time_s"]))

    def record_holes(self, clock_s: float) -> None:
        """Logs the detected holes as scene markers when detection or ranking changed."""
        stored = blackboard.read_value("candidates"), blackboard.read_value("hole_ranking")
        key = (id(stored[0]), id(stored[1]))
        candidates = cast(list[Any], stored[0] or [])
        ranking = cast(list[int], stored[1] or [])
        if not candidates or key == self._scene_key:
            return
        self._scene_key = key
        m = self._messages
        rank_of = {index: rank for rank, index in enumerate(ranking)}
        entities = []
        for candidate in candidates:
            x, y, z = (float(v) * 1e-3 for v in candidate.centroid_world)
            along, across = (float(v) * 1e-3 for v in candidate.extent_mm)
            qx, qy, qz, qw = rotation_to_quaternion(rot_z(candidate.long_axis_world_yaw))
            pose = m.Pose(
                position=m.Vector3(x=x, y=y, z=z), orientation=m.Quaternion(x=qx, y=qy, z=qz, w=qw)
            )
            rank = rank_of.get(candidate.index)
            best = rank == 0
            label = f"#{candidate.index}" + ("" if rank is None else f" rank {rank + 1}")
            entities.append(
                m.SceneEntity(
                    timestamp=self._stamp(clock_s),
                    frame_id="world",
                    id=f"hole-{candidate.index}",
                    cubes=[
                        m.CubePrimitive(
                            pose=pose,
                            size=m.Vector3(x=along, y=across, z=0.002),
                            color=m.Color(r=0.1 if best else 1.0, g=0.8, b=0.1, a=0.8),
                        )
                    ],
                    texts=[
                        m.TextPrimitive(
                            pose=m.Pose(
                                position=m.Vector3(x=x, y=y, z=z + 0.01),
                                orientation=m.Quaternion(w=1.0),
                            ),
                            billboard=True,
                            font_size=14.0,
                            scale_invariant=True,
                            color=m.Color(r=1.0, g=1.0, b=1.0, a=1.0),
                            text=label,
                        )
                    ],
                )
            )
        self._log("/holes", self._holes, m.SceneUpdate(entities=entities), clock_s)

    # -- RunObserver ---------------------------------------------------------------------

    def started(self, episode: RunningEpisode) -> None:
        """Wraps the robot and the camera, subscribes to the tick log, notes the hand-eye."""
        cell = episode.context.cell
        self._clock = cell.clock.now
        self._clock0 = cell.clock.now()
        cell.robot = _RecordingRobot(cell.robot, self)
        cell.camera = _RecordingCamera(cell.camera, self)
        episode.log.subscribe(self.record_snapshot)

    def ticked(self, episode: RunningEpisode) -> None:
        """Logs the force-torque samples since the last tick and any new hole markers."""
        sensor = episode.context.cell.ft_sensor
        for wrench in sensor.samples_since(self._recorded_sequence):
            self.record_wrench(wrench)
            self._recorded_sequence = wrench.sequence
        self.record_holes(self._clock())

    def finished(self, episode: RunningEpisode, result: EpisodeResult | None) -> None:
        """Unwraps the devices and closes the file."""
        cell = episode.context.cell
        if isinstance(cell.robot, _RecordingRobot):
            cell.robot = cell.robot.inner
        if isinstance(cell.camera, _RecordingCamera):
            cell.camera = cell.camera.inner
        self.close()

    def close(self) -> None:
        """Finishes the file; safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._writer.close()


def _calibration(m: Any, intrinsics: CameraIntrinsics, stamp: Any) -> Any:
    k = intrinsics
    return m.CameraCalibration(
        timestamp=stamp,
        frame_id="camera",
        width=k.width,
        height=k.height,
        distortion_model="plumb_bob",
        D=[0.0] * 5,
        K=[k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )


class _RecordingRobot:
    """The cell's robot, with every setpoint and measurement also recorded."""

    def __init__(self, inner: Any, recorder: McapRecorder) -> None:
        self.inner = inner
        self._recorder = recorder

    @property
    def cycle_time(self) -> float:
        return float(self.inner.cycle_time)

    def read_pose(self) -> NDArray[np.float64]:
        pose = np.asarray(self.inner.read_pose(), dtype=float)
        self._recorder.record_measured(pose)
        return pose

    def command(self, T_world_tool: NDArray[np.float64]) -> None:
        self.inner.command(T_world_tool)
        self._recorder.record_setpoint(np.asarray(T_world_tool, dtype=float))

    def stop(self) -> None:
        self.inner.stop()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


class _RecordingCamera:
    """The cell's camera, with every frame also recorded."""

    def __init__(self, inner: Any, recorder: McapRecorder) -> None:
        self.inner = inner
        self._recorder = recorder

    @property
    def intrinsics(self) -> CameraIntrinsics:
        intrinsics: CameraIntrinsics = self.inner.intrinsics
        return intrinsics

    def capture(self, region: CaptureRegion | None = None) -> RGBDFrame:
        frame: RGBDFrame = self.inner.capture(region)
        self._recorder.record_frame(frame)
        return frame

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)
