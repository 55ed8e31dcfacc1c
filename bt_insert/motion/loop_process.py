"""The wall-time control loop in a process of its own, out of reach of the tree's GIL.

In one process the loop thread shares the interpreter lock with perception and scoring:
their Python stretches hold it for up to ``sys.getswitchinterval()`` and more, and at a
3.5 ms cycle the loop then misses deadlines even under ``SCHED_FIFO``
(``benchmarks/bench_control_loop.py`` measures it). :class:`ProcessControlLoop` runs the
unchanged :class:`~bt_insert.motion.control_loop.ControlLoop` in a child process that
opens the robot and the force-torque sensor itself, and offers the tree the same API
(``start``, ``run``, ``cancel``, ``close``, ``safety_fault``, ``moving``, handles).

* Primitives travel to the child pickled, before they begin; handles are updated from the
  child's reports by a listener thread, so a behaviour polls them as before.
* State the tree reads at any time (measured pose, latest wrench, commanded state, cycle
  counts) sits in shared memory, each block behind a sequence counter written by a single
  thread of the child: the writer never waits for a reader, a reader retries a torn read.
* :attr:`ProcessControlLoop.robot` and :attr:`ProcessControlLoop.ft_sensor` are the
  tree's view of the devices: poses and wrenches from shared memory, tare commands
  forwarded to the child.

Lockstep simulation never uses this: its loop is stepped in the tree's own process, which
keeps it deterministic.
"""

from __future__ import annotations

import itertools
import logging
import multiprocessing
import os
import threading
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.shared_memory import SharedMemory
from typing import Any

import numpy as np

from bt_insert.cell import AXES, Cell, Clock, ForceTorqueSensor, Robot, Wrench
from bt_insert.config import Config
from bt_insert.errors import DeviceError, InputError
from bt_insert.geometry import FloatArray
from bt_insert.motion.control_loop import (
    ControlLoop,
    MotionBusyError,
    MotionHandle,
    SafetyEvent,
    workspace_violation,
)
from bt_insert.motion.primitives import MotionMetrics, Primitive, PrimitiveStatus
from bt_insert.motion.trajectory import MotionState

_LOG = logging.getLogger(__name__)
_START_TIMEOUT_S = 60.0
_REQUEST_TIMEOUT_S = 10.0
_CLOSE_TIMEOUT_S = 10.0
_READ_TRIES = 10_000
"""Attempts at a torn-free shared-memory read: a write takes microseconds."""
_REPORT_PERIOD_S = 0.002
"""How often the child reports handle changes and publishes the loop's status."""


@dataclass
class MotionDevices:
    """What the control process drives: the arm and the wrist sensor, with their clock.

    Attributes:
        robot: The arm.
        ft_sensor: The force-torque sensor, started.
        clock: Their shared clock.
        closers: Called when the process ends, last registered first.
    """

    robot: Robot
    ft_sensor: ForceTorqueSensor
    clock: Clock
    closers: list[Callable[[], None]] = field(default_factory=list)


DeviceFactory = Callable[[], MotionDevices]
"""Opens the devices inside the control process; must pickle (a module-level function or a
``functools.partial`` of one), since it is sent to a freshly spawned interpreter."""


class _Block:
    """A float64 record in shared memory behind a sequence counter (a seqlock).

    Exactly one thread writes a block; readers copy it and retry while a write is under
    way (odd counter) or happened during the copy (counter changed).
    """

    def __init__(self, memory: SharedMemory, offset: int, size: int) -> None:
        self._data = np.ndarray((size + 1,), dtype=np.float64, buffer=memory.buf, offset=offset)
        self.size = size

    def write(self, values: FloatArray) -> None:
        self._data[0] += 1.0
        self._data[1:] = values
        self._data[0] += 1.0

    def read(self) -> FloatArray | None:
        """A consistent copy of the record; None before the first write, or when no read
        came out whole in ``_READ_TRIES`` (a writer that died in the middle of a write)."""
        for _ in range(_READ_TRIES):
            before = self._data[0]
            values = self._data[1:].copy()
            if before == self._data[0] and before % 2.0 == 0.0:
                return None if before == 0.0 else values
        return None


_POSE = 16
_WRENCH = 10  # force, torque, timestamp, overload bits, stale, sequence
_STATUS = 5 + 16 + 6 + 6  # cycles, missed, realtime, moving, started, then the MotionState
_BLOCKS = (_POSE, _WRENCH, _STATUS)


class _SharedState:
    """The three blocks: measured pose and wrench (loop thread), status (reporter)."""

    def __init__(self, memory: SharedMemory) -> None:
        self.memory = memory
        offsets = np.cumsum([0, *[8 * (size + 1) for size in _BLOCKS]])
        self.pose, self.wrench, self.status = (
            _Block(memory, int(offset), size)
            for offset, size in zip(offsets, _BLOCKS, strict=False)
        )

    @staticmethod
    def nbytes() -> int:
        return 8 * sum(size + 1 for size in _BLOCKS)

    def close(self) -> None:
        """Drops the views into the memory, then unmaps it (reading after this fails)."""
        del self.pose, self.wrench, self.status
        self.memory.close()


def _encode_wrench(wrench: Wrench, stale: bool) -> FloatArray:
    bits = sum(1 << index for index, axis in enumerate(AXES) if axis in wrench.overload)
    tail = [wrench.timestamp, bits, float(stale), float(wrench.sequence)]
    return np.concatenate([wrench.force, wrench.torque, tail])


def _decode_wrench(values: FloatArray) -> tuple[Wrench, bool]:
    bits = int(values[7])
    overload = tuple(axis for index, axis in enumerate(AXES) if bits & (1 << index))
    wrench = Wrench(
        values[0:3].copy(), values[3:6].copy(), float(values[6]), overload, int(values[9])
    )
    return wrench, bool(values[8])


class _PublishingRobot:
    """The child's robot as the loop sees it: every pose read is also published."""

    def __init__(self, robot: Robot, block: _Block) -> None:
        self._robot = robot
        self._block = block

    @property
    def cycle_time(self) -> float:
        return self._robot.cycle_time

    def read_pose(self) -> FloatArray:
        pose = np.asarray(self._robot.read_pose(), dtype=float)
        self._block.write(pose.ravel())
        return pose

    def command(self, T_world_tool: FloatArray) -> None:
        self._robot.command(T_world_tool)

    def stop(self) -> None:
        self._robot.stop()


class _PublishingSensor:
    """The child's sensor as the loop sees it: every sample read is also published."""

    def __init__(self, sensor: ForceTorqueSensor, block: _Block) -> None:
        self._sensor = sensor
        self._block = block
        self._latest: Wrench | None = None

    def latest(self) -> Wrench | None:
        self._latest = self._sensor.latest()
        return self._latest

    def samples_since(self, sequence: int) -> list[Wrench]:
        return self._sensor.samples_since(sequence)

    def is_stale(self, now: float | None = None) -> bool:
        stale = self._sensor.is_stale(now)
        if self._latest is not None:  # the loop reads latest(), then is_stale(), each cycle
            self._block.write(_encode_wrench(self._latest, stale))
        return stale

    def bias(self) -> None:
        self._sensor.bias()

    def clear_bias(self) -> None:
        self._sensor.clear_bias()

    def close(self) -> None:
        self._sensor.close()


def _publish_status(loop: ControlLoop, started: bool, block: _Block) -> None:
    state = loop.commanded if started else None
    head = [loop.cycles, loop.missed_deadlines, float(loop.realtime), float(loop.moving)]
    if state is None:
        block.write(np.concatenate([head, [0.0], np.zeros(_STATUS - 5)]))
        return
    block.write(
        np.concatenate([head, [1.0], state.pose.ravel(), state.velocity, state.acceleration])
    )


def _serve(factory: DeviceFactory, config: Config, conn: Connection, memory_name: str) -> None:
    """The control process: opens the devices, runs the loop, serves the parent."""
    memory = SharedMemory(name=memory_name)
    shared = _SharedState(memory)
    devices: MotionDevices | None = None
    try:
        devices = factory()
        cell = Cell(
            robot=_PublishingRobot(devices.robot, shared.pose),
            camera=None,  # type: ignore[arg-type]  # the loop never uses the camera
            ft_sensor=_PublishingSensor(devices.ft_sensor, shared.wrench),
            clock=devices.clock,
            T_tool_camera=np.eye(4),
        )
        loop = ControlLoop(cell, config)
        shared.pose.write(np.asarray(devices.robot.read_pose(), dtype=float).ravel())
    except BaseException as error:  # reported to the parent, which raises it
        conn.send(("error", f"{type(error).__name__}: {error}"))
        if devices is not None:
            _close_devices(devices)
        shared.close()
        return
    conn.send(("ready", loop.cycle_time))
    _share_priority(config.motion.realtime_priority)
    _Reporter(loop, devices.ft_sensor, conn, shared).serve()
    loop.close()
    _close_devices(devices)
    _publish_status(loop, False, shared.status)
    conn.send(("closed", None))
    shared.close()


def _share_priority(priority: int) -> None:
    # The reporter shares the interpreter lock with the loop thread: preempted by another
    # process while holding it, it would stall the loop however high the loop's priority.
    # Under SCHED_FIFO it runs just below the loop, so nothing else preempts it.
    if priority <= 0:
        return
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(max(1, priority - 1)))
    except (AttributeError, OSError) as error:
        _LOG.warning("control process: SCHED_FIFO for the reporter refused (%s)", error)


def _close_devices(devices: MotionDevices) -> None:
    while devices.closers:
        try:
            devices.closers.pop()()
        except Exception:  # keep closing the others
            _LOG.exception("control process: closing a device failed")


class _Reporter:
    """The child's main thread: runs the parent's requests, reports handle changes."""

    def __init__(
        self,
        loop: ControlLoop,
        sensor: ForceTorqueSensor,
        conn: Connection,
        shared: _SharedState,
    ) -> None:
        self._loop = loop
        self._sensor = sensor
        self._conn = conn
        self._shared = shared
        self._handles: dict[int, tuple[MotionHandle, tuple[Any, ...] | None]] = {}
        self._fault: SafetyEvent | None = None
        self._started = False

    def serve(self) -> None:
        while True:
            _publish_status(self._loop, self._started, self._shared.status)
            self._report()
            if not self._conn.poll(_REPORT_PERIOD_S):
                continue
            message = self._conn.recv()
            if message[0] == "close":
                return
            self._handle(message)

    def _handle(self, message: tuple[Any, ...]) -> None:
        kind = message[0]
        if kind == "start":
            self._loop.start()
            self._started = True
            _publish_status(self._loop, True, self._shared.status)
            self._conn.send(("reply", message[1], None))
        elif kind == "run":
            _, key, primitive = message
            try:
                handle = self._loop.run(primitive)
            except (MotionBusyError, InputError, RuntimeError) as error:
                self._conn.send(("handle", key, PrimitiveStatus.FAILED, str(error), False, None))
            else:
                self._handles[key] = (handle, None)
        elif kind == "cancel":
            self._loop.cancel()
        elif kind in ("bias", "clear_bias"):
            try:
                getattr(self._sensor, kind)()
            except DeviceError as error:
                self._conn.send(("reply", message[1], f"{type(error).__name__}: {error}"))
            else:
                self._conn.send(("reply", message[1], None))
        elif kind == "lateness":
            self._conn.send(("reply", message[1], self._loop.wakeup_lateness_s()))

    def _report(self) -> None:
        for key, (handle, sent) in list(self._handles.items()):
            # Done is read first: a handle that finishes after it is reported next time,
            # never forgotten between its snapshot and the check.
            done = handle.done
            snapshot = (handle.status, handle.reason, handle.safety, handle.metrics)
            if snapshot != sent:
                self._conn.send(("handle", key, *snapshot))
                self._handles[key] = (handle, snapshot)
            if done:
                del self._handles[key]
        fault = self._loop.safety_fault
        if fault is not None and fault is not self._fault:
            self._fault = fault
            self._conn.send(("fault", fault))


class ProcessControlLoop:
    """A :class:`~bt_insert.motion.control_loop.ControlLoop` running in its own process.

    The process is spawned (a fresh interpreter, no state inherited from the tree's
    threads) when this object is built: it opens the devices with ``devices`` and holds
    them until :meth:`close`. :meth:`start` takes the measured pose as the held setpoint
    and starts streaming, as on :class:`ControlLoop`.

    Args:
        devices: Opens the robot and the force-torque sensor in the child; must pickle.
        config: Full configuration (``motion.realtime_priority`` applies in the child).

    Raises:
        DeviceError: If the devices cannot be opened (the child's error is named), or the
            process does not come up within a minute.
    """

    lockstep = False

    def __init__(self, devices: DeviceFactory, config: Config) -> None:
        self._config = config
        self._memory = SharedMemory(create=True, size=_SharedState.nbytes())
        np.ndarray((_SharedState.nbytes(),), np.uint8, buffer=self._memory.buf)[:] = 0
        self._shared = _SharedState(self._memory)
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        self._process = context.Process(
            target=_serve,
            args=(devices, config, child, self._memory.name),
            name="bt_insert-control",
            daemon=True,
        )
        self._send_lock = threading.Lock()
        self._lock = threading.Lock()
        self._handles: dict[int, MotionHandle] = {}
        self._keys = itertools.count()
        self._replies: dict[int, tuple[threading.Event, list[Any]]] = {}
        self._current: MotionHandle | None = None
        self._fault: SafetyEvent | None = None
        self._dead: str | None = None
        self._started = False
        self._closed = False
        self._released = False
        self._last_status = np.zeros(_STATUS)
        self._process.start()
        child.close()
        if not self._conn.poll(_START_TIMEOUT_S):
            self._process.kill()
            self._release()
            raise DeviceError("control process: no answer within a minute of starting")
        kind, detail = self._conn.recv()
        if kind != "ready":
            self._process.join(_CLOSE_TIMEOUT_S)
            self._release()
            raise DeviceError(f"control process: could not open the devices: {detail}")
        self._listener = threading.Thread(
            target=self._listen, name="bt_insert-control-listener", daemon=True
        )
        self._listener.start()
        self._cycle_time = float(detail)
        self.robot = ProcessRobot(self)
        self.ft_sensor = ProcessFTSensor(self)

    # -- the ControlLoop API ---------------------------------------------------------

    @property
    def cycle_time(self) -> float:
        """Control cycle in seconds."""
        return self._cycle_time

    @property
    def cycles(self) -> int:
        """Cycles run so far."""
        return int(self._status()[0])

    @property
    def missed_deadlines(self) -> int:
        """Periods in which no setpoint went out before the period ended."""
        return int(self._status()[1])

    @property
    def realtime(self) -> bool:
        """True when the child's loop thread runs under ``SCHED_FIFO``."""
        return bool(self._status()[2])

    @property
    def safety_fault(self) -> SafetyEvent | None:
        """The last safety abort, or None."""
        with self._lock:
            return self._fault

    @property
    def commanded(self) -> MotionState:
        """The state commanded in the last reported cycle.

        Raises:
            RuntimeError: Before :meth:`start`.
        """
        status = self._status()
        if not status[4]:
            raise RuntimeError("control loop: call start() first")
        return MotionState(
            status[5:21].reshape(4, 4).copy(), status[21:27].copy(), status[27:33].copy()
        )

    @property
    def moving(self) -> bool:
        """True while a primitive or a brake ramp runs or the commanded state is not at rest."""
        with self._lock:
            running = self._current is not None and not self._current.done
        return running or bool(self._status()[3])

    def wakeup_lateness_s(self) -> FloatArray:
        """Wake-up lateness of recent cycles relative to their deadline, s, oldest first."""
        result = self._request("lateness")
        return np.asarray(result, dtype=float)

    def start(self) -> None:
        """Takes the measured pose as the held setpoint and starts streaming setpoints.

        Raises:
            RuntimeError: If already started, closed, or the process died.
        """
        with self._lock:
            if self._started or self._closed:
                raise RuntimeError("control loop: start() may be called once")
            self._started = True
        self._request("start")

    def run(self, primitive: Primitive) -> MotionHandle:
        """Starts a primitive at the next cycle of the child's loop.

        Args:
            primitive: A fresh primitive (it is pickled to the child, which runs it).

        Returns:
            Its handle, updated as the child reports.

        Raises:
            MotionBusyError: If another primitive is still running.
            InputError: If a target of the primitive is outside ``motion.workspace``.
            RuntimeError: Before :meth:`start`, after :meth:`close`, or if the process died.
        """
        with self._lock:
            self._check_alive()
        state = self.commanded
        with self._lock:
            self._check_alive()
            busy = self._current
            if busy is not None and not busy.done:
                raise MotionBusyError(
                    f"cannot start {primitive.name}: {busy.name} is still running; cancel it first"
                )
        for point in primitive.workspace_points(state):
            violation = workspace_violation(point, self._config)
            if violation is not None:
                raise InputError(f"{primitive.name}: target refused: {violation}")
        handle = MotionHandle(primitive.name)
        key = next(self._keys)
        with self._lock:
            self._handles[key] = handle
            self._current = handle
        self._send(("run", key, primitive))
        return handle

    def cancel(self) -> None:
        """Cancels the running primitive; the child's loop brakes to rest.

        The handle reads CANCELLED at once; :attr:`moving` stays True until the child
        reports the tool at rest.
        """
        with self._lock:
            current = self._current
        if current is not None:
            current._finish(PrimitiveStatus.CANCELLED, "cancelled")
        if not self._closed and self._dead is None:
            self._send(("cancel",))

    def step(self, n_cycles: int = 1) -> None:
        """Never: this loop runs on wall time.

        Raises:
            RuntimeError: Always.
        """
        raise RuntimeError("control loop: step() needs a lockstep cell; this one runs on wall time")

    def close(self) -> None:
        """Cancels motion, brakes to rest, stops the loop and the devices; idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        if self._dead is None:
            try:
                self._send(("cancel",))
                self._send(("close",))
            except (OSError, RuntimeError):
                pass
        self._process.join(_CLOSE_TIMEOUT_S)
        if self._process.is_alive():
            _LOG.error("control process: did not stop within %.0f s; killed", _CLOSE_TIMEOUT_S)
            self._process.kill()
            self._process.join()
        self._listener.join(_CLOSE_TIMEOUT_S)
        self._release()

    # -- plumbing --------------------------------------------------------------------

    def _status(self) -> FloatArray:
        with self._lock:
            if self._released:
                return self._last_status
            values = self._shared.status.read()
        if values is not None:
            self._last_status = values
        return self._last_status

    def _read(self, block: str) -> FloatArray | None:
        # A pose or wrench block; None when never written or the memory is released.
        with self._lock:
            return None if self._released else getattr(self._shared, block).read()

    def _check_alive(self) -> None:
        if self._closed:
            raise RuntimeError("control loop: closed")
        if self._dead is not None:
            raise RuntimeError(f"control loop: process stopped: {self._dead}")

    def _send(self, message: tuple[Any, ...]) -> None:
        with self._send_lock:
            self._conn.send(message)

    def _request(self, kind: str) -> Any:
        with self._lock:
            self._check_alive()
            key = next(self._keys)
            done = threading.Event()
            answer: list[Any] = []
            self._replies[key] = (done, answer)
        self._send((kind, key))
        if not done.wait(_REQUEST_TIMEOUT_S):
            raise DeviceError(f"control process: no answer to {kind} within {_REQUEST_TIMEOUT_S} s")
        if self._dead is not None and not answer:
            raise RuntimeError(f"control loop: process stopped: {self._dead}")
        return answer[0] if answer else None

    def _listen(self) -> None:
        try:
            while True:
                message = self._conn.recv()
                kind = message[0]
                if kind == "closed":
                    return
                if kind == "handle":
                    self._on_handle(*message[1:])
                elif kind == "fault":
                    with self._lock:
                        self._fault = message[1]
                elif kind == "reply":
                    with self._lock:
                        done, answer = self._replies.pop(message[1])
                    answer.append(message[2])
                    done.set()
        except (EOFError, OSError) as error:
            self._on_death(f"the connection broke ({type(error).__name__})")
        except Exception:
            self._on_death(traceback.format_exc(limit=3))

    def _on_handle(
        self,
        key: int,
        status: PrimitiveStatus,
        reason: str,
        safety: bool,
        metrics: MotionMetrics | None,
    ) -> None:
        with self._lock:
            handle = self._handles.get(key)
        if handle is None:
            return
        if metrics is not None:
            handle._publish(metrics)
        if status is not PrimitiveStatus.RUNNING:
            handle._finish(status, reason, safety)
            with self._lock:
                self._handles.pop(key, None)

    def _on_death(self, why: str) -> None:
        with self._lock:
            if self._closed:
                return
            self._dead = why
            handles = list(self._handles.values())
            self._handles.clear()
            replies = list(self._replies.values())
            self._replies.clear()
            now = self._shared_time()
            self._fault = SafetyEvent(now, "control process", f"control process stopped: {why}")
        for handle in handles:
            handle._finish(PrimitiveStatus.FAILED, f"control process stopped: {why}", safety=True)
        for done, _ in replies:
            done.set()

    def _shared_time(self) -> float:
        # Called with the lock held.
        values = None if self._released else self._shared.wrench.read()
        return 0.0 if values is None else float(values[6])

    def _release(self) -> None:
        with self._lock:
            if self._released:
                return
            self._status_before_release()
            self._released = True
        try:
            self._conn.close()
        finally:
            self._shared.close()
            self._memory.unlink()

    def _status_before_release(self) -> None:
        values = self._shared.status.read()
        if values is not None:
            self._last_status = values


class ProcessRobot:
    """The tree's view of the arm the control process drives: poses from shared memory.

    Args:
        loop: The process loop.
    """

    def __init__(self, loop: ProcessControlLoop) -> None:
        self._loop = loop

    @property
    def cycle_time(self) -> float:
        """Control cycle in seconds."""
        return self._loop.cycle_time

    def read_pose(self) -> FloatArray:
        """The pose the arm reported in the last cycle.

        Raises:
            DeviceError: If the control process has not read a pose yet.
        """
        values = self._loop._read("pose")
        if values is None:
            raise DeviceError("control process: no pose read yet, or the loop is closed")
        return values.reshape(4, 4)

    def command(self, T_world_tool: FloatArray) -> None:
        """Refused: setpoints come from the control process's own loop.

        Raises:
            RuntimeError: Always.
        """
        raise RuntimeError("the control process commands the arm; run a primitive instead")

    def stop(self) -> None:
        """Brakes the arm to rest through the loop (it keeps holding the pose)."""
        if not self._loop._closed and self._loop._dead is None:
            self._loop.cancel()


class ProcessFTSensor:
    """The tree's view of the sensor the control process reads: samples from shared memory.

    Args:
        loop: The process loop.
    """

    def __init__(self, loop: ProcessControlLoop) -> None:
        self._loop = loop

    def latest(self) -> Wrench | None:
        """The sample the loop read in its last cycle, or None before the first."""
        values = self._loop._read("wrench")
        return None if values is None else _decode_wrench(values)[0]

    def samples_since(self, sequence: int) -> list[Wrench]:
        """The loop's last sample when it is newer than ``sequence``; the loop itself
        checks every sample in the control process.

        Args:
            sequence: The last sample already seen.
        """
        latest = self.latest()
        return [latest] if latest is not None and latest.sequence > sequence else []

    def is_stale(self, now: float | None = None) -> bool:
        """Whether the loop found the data stale in its last cycle (``now`` is not used)."""
        values = self._loop._read("wrench")
        return True if values is None else _decode_wrench(values)[1]

    def bias(self) -> None:
        """Tares the sensor in the control process.

        Raises:
            DeviceError: If the sensor refuses.
        """
        self._forward("bias")

    def clear_bias(self) -> None:
        """Removes the tare in the control process.

        Raises:
            DeviceError: If the sensor refuses.
        """
        self._forward("clear_bias")

    def close(self) -> None:
        """Nothing: the control process closes the sensor."""

    def _forward(self, kind: str) -> None:
        error = self._loop._request(kind)
        if error is not None:
            raise DeviceError(f"control process: {kind}: {error}")
