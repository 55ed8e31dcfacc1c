"""The fixed-cycle control loop: one primitive at a time, one setpoint per robot cycle.

Two modes, chosen by the cell:

* **wall time** (real cell): :meth:`ControlLoop.start` launches a thread that wakes on a
  grid of deadlines ``t0 + k * cycle_time`` on ``time.monotonic``, counts the periods in
  which no setpoint went out in time, and records the wake-up lateness (jitter). On a
  busy machine ordinary scheduling misses deadlines; ``motion.realtime_priority`` runs the
  thread under ``SCHED_FIFO`` (needs ``CAP_SYS_NICE``). Other Python threads can still
  hold the GIL for up to ``sys.getswitchinterval()`` (5 ms by default): lower it in the
  application if they run pure-Python work;
* **lockstep** (simulated cell, ``cell.lockstep``): no thread; :meth:`ControlLoop.step`
  runs cycles and advances the simulated world by one cycle after each.

Each cycle reads the measured pose and the latest wrench, applies the safety rules (force
or torque above the limit, sensor overload, stale force data: the active primitive fails
at once), asks the primitive for its setpoint, refuses setpoints outside the workspace box
and commands the robot. Whenever motion stops for any reason other than reaching a target
at rest (cancel, failure, safety, a contact primitive succeeding while moving) the loop
brakes to rest with :class:`~bt_insert.motion.primitives.Stop`, so the commanded position
never jumps. Without a primitive it streams the held pose, as real-time interfaces
require.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bt_insert.cell import Cell, Wrench
from bt_insert.config import Config
from bt_insert.errors import BtInsertError, DeviceError, InputError
from bt_insert.geometry import FloatArray
from bt_insert.motion.primitives import MotionMetrics, Primitive, PrimitiveStatus, Stop
from bt_insert.motion.trajectory import MotionState, TrajectoryError

_LOG = logging.getLogger(__name__)
_AXES = ("x", "y", "z")
_TIMING_HISTORY = 200_000
_CLOSE_TIMEOUT_S = 2.0
_FLOAT64 = np.dtype(np.float64)
_CLEAR_MARGIN = 1.0 - 1e-9
"""Share of a squared limit under which a sample is safe whatever the rounding."""


class MotionBusyError(BtInsertError, RuntimeError):
    """A primitive was started while another one is still running."""


@dataclass(frozen=True)
class SafetyEvent:
    """A safety rule that aborted a primitive.

    Attributes:
        time: Clock time of the cycle, s.
        primitive: Name of the aborted primitive.
        reason: Which rule, with the value and the limit.
    """

    time: float
    primitive: str
    reason: str


class MotionHandle:
    """The tree's view of one primitive run; safe to read from any thread.

    Args:
        name: Name of the primitive.
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self._lock = threading.Lock()
        self._finished = threading.Event()
        self._status = PrimitiveStatus.RUNNING
        self._reason = ""
        self._safety = False
        self._metrics = MotionMetrics()

    @property
    def status(self) -> PrimitiveStatus:
        """Current status."""
        with self._lock:
            return self._status

    @property
    def reason(self) -> str:
        """Why it ended (empty while running)."""
        with self._lock:
            return self._reason

    @property
    def safety(self) -> bool:
        """True when a safety rule aborted it."""
        with self._lock:
            return self._safety

    @property
    def metrics(self) -> MotionMetrics:
        """A snapshot of its metrics."""
        with self._lock:
            return self._metrics.copy()

    @property
    def done(self) -> bool:
        """True once it left RUNNING."""
        return self._finished.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """Blocks until the primitive ends (for scripts on a wall-time loop, not for behaviours).

        Args:
            timeout: Seconds to wait at most; None waits forever.

        Returns:
            True if it ended.
        """
        return self._finished.wait(timeout)

    def _publish(self, metrics: MotionMetrics) -> None:
        with self._lock:
            self._metrics = metrics.copy()

    def _finish(self, status: PrimitiveStatus, reason: str, safety: bool = False) -> bool:
        with self._lock:
            if self._status is not PrimitiveStatus.RUNNING:
                return False
            self._status = status
            self._reason = reason
            self._safety = safety
        self._finished.set()
        return True


def workspace_violation(position: FloatArray, config: Config) -> str | None:
    """Describes how a position leaves ``motion.workspace``.

    Args:
        position: 3-vector in mm.
        config: Full configuration.

    Returns:
        ``"z=-1.20 mm is below motion.workspace.min_mm z=0.00 mm"`` or None when inside.
    """
    box = config.motion.workspace
    # Python floats: the loop checks every setpoint, and numpy scalars are slow to compare.
    values = np.asarray(position, dtype=float).tolist()
    for axis, value, low, high in zip(_AXES, values, box.min_mm, box.max_mm, strict=True):
        if not math.isfinite(value):
            return f"{axis}={value} is not a number"
        if not value >= low:
            return f"{axis}={value:.2f} mm is below motion.workspace.min_mm {axis}={low:.2f} mm"
        if not value <= high:
            return f"{axis}={value:.2f} mm is above motion.workspace.max_mm {axis}={high:.2f} mm"
    return None


def duration_violation(name: str, elapsed_s: float, config: Config) -> str | None:
    """Describes a primitive that ran past ``motion.max_primitive_s``.

    No primitive of a sound configuration runs that long; one that does crawls (limits
    set too low) or waits for something that does not come, and the episode would hang.

    Args:
        name: The primitive's name.
        elapsed_s: How long it has run.
        config: Full configuration (``motion`` section).

    Returns:
        The reason naming the key, or None within the bound.
    """
    bound = config.motion.max_primitive_s
    if elapsed_s <= bound:
        return None
    return (
        f"{name} ran {elapsed_s:.1f} s, longer than motion.max_primitive_s {bound:g} s (its "
        "speed limits are too low for its path, or it waits for what does not come)"
    )


def safety_violation(
    wrench: Wrench | None, stale: bool, config: Config, backing_off: bool = False
) -> str | None:
    """Applies the per-cycle safety rules to the latest sensor sample.

    Args:
        wrench: Latest sample, None if none arrived.
        stale: Whether the sensor reports its data as stale.
        config: Full configuration (``safety`` section).
        backing_off: True while a primitive only moves away from contact or stops: the
            force and torque limits are then ``safety.backoff_factor`` times higher.

    Returns:
        The reason naming the value and the limit, or None when all is well.
    """
    if wrench is None or stale:
        age = "no sample yet" if wrench is None else f"last sample at t={wrench.timestamp:.4f} s"
        limit = config.safety.stale_periods
        return f"force-torque data stale ({age}; limit {limit} sensor periods)"
    return sample_violation(wrench, config, backing_off)


def sample_violation(wrench: Wrench, config: Config, backing_off: bool = False) -> str | None:
    """Applies the safety rules on values to one sample (not its age).

    A sample that is not finite or has an overload bit set is a violation in every phase:
    the sensor cannot tell the force then. The force and torque limits are raised by
    ``safety.backoff_factor`` while backing off, so that a jammed peg can be pulled out
    while a collision on the way still stops the arm.

    Args:
        wrench: The sample.
        config: Full configuration (``safety`` section).
        backing_off: Whether a primitive that only relieves force runs.

    Returns:
        The reason naming the value and the limit, or None when the sample is safe.
    """
    if _clearly_safe(wrench, config, backing_off):
        return None
    safety = config.safety
    values = np.concatenate([np.ravel(wrench.force), np.ravel(wrench.torque)])
    if values.shape != (6,) or not np.all(np.isfinite(values)):
        return f"force-torque sample is not finite: {np.array2string(values, precision=3)}"
    if wrench.overload:
        return f"force-torque sensor overload on {', '.join(wrench.overload)}"
    scale, during = (safety.backoff_factor, " while backing off") if backing_off else (1.0, "")
    # Written as "not within" so that a value that fails every comparison never passes.
    force = wrench.force_norm
    if not force <= scale * safety.max_force_n:
        limit = "safety.max_force_n" if scale == 1.0 else f"{scale:g} x safety.max_force_n"
        return f"force {force:.2f} N above {limit} {scale * safety.max_force_n:.2f} N{during}"
    torque = float(np.linalg.norm(values[3:]))
    if not torque <= scale * safety.max_torque_nm:
        limit = "safety.max_torque_nm" if scale == 1.0 else f"{scale:g} x safety.max_torque_nm"
        return (
            f"torque {torque:.3f} N m above {limit} {scale * safety.max_torque_nm:.3f} N m{during}"
        )
    return None


def _clearly_safe(wrench: Wrench, config: Config, backing_off: bool) -> bool:
    """Whether :func:`sample_violation` finds nothing, decided on Python floats.

    The loop checks every sample, and numpy's calls cost more than the arithmetic on six
    floats. The squared magnitudes summed here may differ from numpy's norms in the last
    bits, so a sample counts as clearly safe only with a margin of 1e-9 under each limit;
    any other sample (near a limit, not finite, overloaded, not six float64 values) goes
    through the rules themselves, which decide and word the reason exactly as before.
    """
    force, torque = wrench.force, wrench.torque
    if (
        type(force) is not np.ndarray
        or type(torque) is not np.ndarray
        or force.dtype is not _FLOAT64
        or torque.dtype is not _FLOAT64
        or force.shape != (3,)
        or torque.shape != (3,)
        or wrench.overload
    ):
        return False
    safety = config.safety
    scale = safety.backoff_factor if backing_off else 1.0
    force_limit, torque_limit = scale * safety.max_force_n, scale * safety.max_torque_nm
    if not (force_limit > 0.0 and torque_limit > 0.0):
        return False
    fx, fy, fz = force.tolist()
    tx, ty, tz = torque.tolist()
    # Not finite (NaN, inf or an overflow) fails both comparisons.
    return (
        fx * fx + fy * fy + fz * fz <= _CLEAR_MARGIN * force_limit * force_limit
        and tx * tx + ty * ty + tz * tz <= _CLEAR_MARGIN * torque_limit * torque_limit
    )


class RepeatedSamples:
    """Counts bit-identical consecutive samples: a live sensor's noise always moves some
    axis, so a long run of repeats is a frozen stream (a hung converter or firmware
    resending its last sample), which :meth:`ForceTorqueSensor.is_stale` cannot see.

    Only numbered samples count: a source that does not number its samples
    (``sequence`` 0) cannot tell a new sample from a second read of the same one.

    Args:
        limit: Repeats that make the data frozen (``safety.frozen_samples``); 0 never.
    """

    def __init__(self, limit: int) -> None:
        self._limit = limit
        self._values: list[float] | None = None
        self._run = 0

    def add(self, sample: Wrench) -> str | None:
        """Takes the next sample of the stream.

        Args:
            sample: The sample, in the order received.

        Returns:
            The reason when the stream has been frozen for ``limit`` samples, else None.
        """
        if self._limit == 0 or sample.sequence == 0:
            return None
        # Compared as Python floats: equal exactly as np.array_equal has it (NaN never,
        # -0.0 and 0.0 alike), at a fraction of its cost per sample.
        values = [*np.ravel(sample.force).tolist(), *np.ravel(sample.torque).tolist()]
        if self._values is not None and values == self._values:
            self._run += 1
        else:
            self._values, self._run = values, 1
        if self._run < self._limit:
            return None
        return (
            f"force-torque data frozen: {self._run} bit-identical samples in a row "
            f"(safety.frozen_samples {self._limit})"
        )


class ControlLoop:
    """Runs motion primitives on a cell at the robot's control cycle.

    Args:
        cell: The cell (robot, force-torque sensor, clock; ``advance`` in lockstep).
        config: Full configuration.
    """

    def __init__(self, cell: Cell, config: Config) -> None:
        self._cell = cell
        self._config = config
        self._cycle_time = float(cell.robot.cycle_time)
        if not (self._cycle_time > 0.0 and math.isfinite(self._cycle_time)):
            raise InputError(
                f"control loop: robot cycle time must be positive, got {self._cycle_time}"
            )
        self._lock = threading.RLock()
        self._state: MotionState | None = None
        self._pending: tuple[Primitive, MotionHandle] | None = None
        self._active: tuple[Primitive, MotionHandle] | None = None
        self._brake: Stop | None = None
        self._brake_requested = False
        self._safety_fault: SafetyEvent | None = None
        self._checked_sequence = 0
        self._passed: tuple[Wrench, bool] | None = None
        """The last sample found safe, and whether the limits were the backing-off ones."""
        self._repeats = RepeatedSamples(config.safety.frozen_samples)
        self._cycles = 0
        self._missed_deadlines = 0
        self._lateness: deque[float] = deque(maxlen=_TIMING_HISTORY)
        self._thread: threading.Thread | None = None
        self._stop_thread = threading.Event()
        self._at_rest = threading.Event()
        self._thread_error: BaseException | None = None
        self._realtime = False
        self._closed = False

    @property
    def lockstep(self) -> bool:
        """True when the loop is stepped with the simulated cell."""
        return self._cell.lockstep

    @property
    def cycle_time(self) -> float:
        """Control cycle in seconds."""
        return self._cycle_time

    @property
    def cycles(self) -> int:
        """Cycles run so far."""
        with self._lock:
            return self._cycles

    @property
    def missed_deadlines(self) -> int:
        """Periods in which no setpoint went out before the period ended (wall time)."""
        with self._lock:
            return self._missed_deadlines

    @property
    def realtime(self) -> bool:
        """True when the wall-time thread runs under ``SCHED_FIFO``."""
        with self._lock:
            return self._realtime

    @property
    def safety_fault(self) -> SafetyEvent | None:
        """The last safety abort, or None."""
        with self._lock:
            return self._safety_fault

    @property
    def commanded(self) -> MotionState:
        """The state commanded in the last cycle.

        Raises:
            RuntimeError: Before :meth:`start`.
        """
        with self._lock:
            return self._require_state()

    @property
    def moving(self) -> bool:
        """True while a primitive or a brake ramp runs or the commanded state is not at rest."""
        with self._lock:
            return (
                self._pending is not None
                or self._active is not None
                or self._brake is not None
                or self._brake_requested
                or (self._state is not None and not self._state.is_at_rest())
            )

    def wakeup_lateness_s(self) -> FloatArray:
        """Wake-up lateness of recent wall-time cycles relative to their deadline, s.

        Returns:
            1-D array, oldest first (empty in lockstep).
        """
        with self._lock:
            return np.array(self._lateness, dtype=float)

    def start(self) -> None:
        """Takes the measured pose as the held setpoint and, in wall time, starts the thread.

        Raises:
            RuntimeError: If already started or closed.
        """
        with self._lock:
            if self._state is not None or self._closed:
                raise RuntimeError("control loop: start() may be called once")
            self._state = MotionState.at_rest(self._cell.robot.read_pose())
        if not self.lockstep:
            self._thread = threading.Thread(
                target=self._run_wall_time, name="bt_insert-control", daemon=True
            )
            self._thread.start()

    def run(self, primitive: Primitive) -> MotionHandle:
        """Starts a primitive at the next cycle.

        Args:
            primitive: A fresh primitive.

        Returns:
            Its handle.

        Raises:
            MotionBusyError: If another primitive is still running.
            InputError: If a target of the primitive is outside ``motion.workspace``.
            RuntimeError: Before :meth:`start`, after :meth:`close`, or if the wall-time
                thread died.
        """
        with self._lock:
            state = self._require_state()
            if self._closed:
                raise RuntimeError("control loop: closed")
            if self._thread_error is not None:
                raise RuntimeError(f"control loop: thread stopped: {self._thread_error!r}")
            busy = self._pending or self._active
            if busy is not None and not busy[1].done:
                raise MotionBusyError(
                    f"cannot start {primitive.name}: {busy[0].name} is still running; "
                    "cancel it first"
                )
            for point in primitive.workspace_points(state):
                violation = workspace_violation(point, self._config)
                if violation is not None:
                    raise InputError(f"{primitive.name}: target refused: {violation}")
            handle = MotionHandle(primitive.name)
            self._pending = (primitive, handle)
            self._at_rest.clear()
            return handle

    def cancel(self) -> None:
        """Cancels the running primitive; the loop brakes to rest within the jerk limit.

        The handle reads CANCELLED at once; :attr:`moving` stays True until the tool is at
        rest. A primitive started during the ramp takes over from the braking state.
        """
        with self._lock:
            for entry in (self._pending, self._active):
                if entry is not None:
                    entry[0].abort(PrimitiveStatus.CANCELLED, "cancelled")
                    entry[1]._finish(PrimitiveStatus.CANCELLED, "cancelled")
            if self._active is not None:
                self._brake_requested = True
            self._pending = None
            self._active = None

    def step(self, n_cycles: int = 1) -> None:
        """Runs cycles in lockstep: setpoint, command, then the world advances one cycle.

        Args:
            n_cycles: Number of cycles.

        Raises:
            RuntimeError: If the cell is not a lockstep cell or the loop is not started.
        """
        advance = self._cell.advance
        if advance is None:
            raise RuntimeError(
                "control loop: step() needs a lockstep cell; this one runs on wall time"
            )
        with self._lock:
            self._require_state()
        for _ in range(n_cycles):
            self._cycle()
            try:
                advance(self._cycle_time)
            except Exception as error:
                # The simulated world stands for the devices: its failure is a device fault.
                self._device_fault("cell failed to advance", error)

    def close(self) -> None:
        """Cancels motion, brakes to rest, stops the thread and the robot stream; idempotent.

        The thread is stopped and ``robot.stop()`` is called even when braking fails; a
        device that fails meanwhile is recorded as :attr:`safety_fault`.

        Raises:
            DeviceError: If ``robot.stop()`` itself fails (after everything else is done).
        """
        with self._lock:
            if self._closed:
                return
            started = self._state is not None
            self.cancel()
        try:
            if started:
                if self._thread is not None:
                    self._at_rest.wait(_CLOSE_TIMEOUT_S)
                elif self._cell.advance is not None:
                    for _ in range(math.ceil(_CLOSE_TIMEOUT_S / self._cycle_time)):
                        if not self.moving:
                            break
                        self.step(1)
        finally:
            self._stop_thread.set()
            if self._thread is not None:
                self._thread.join()
            with self._lock:
                self._closed = True
            if started:
                self._cell.robot.stop()

    def _require_state(self) -> MotionState:
        if self._state is None:
            raise RuntimeError("control loop: call start() first")
        return self._state

    def _cycle(self) -> None:
        cell = self._cell
        now = cell.clock.now()
        try:
            measured = np.asarray(cell.robot.read_pose(), dtype=float)
            # Every sample since the last cycle is checked, not only the newest: the sensor
            # may outpace the loop, and one saturated or NaN sample is a fault.
            arrived = cell.ft_sensor.samples_since(self._checked_sequence)
            wrench = cell.ft_sensor.latest()
            stale = cell.ft_sensor.is_stale(now)
        except Exception as error:
            # Without a measurement there is no safe setpoint: abort and skip the cycle.
            # Any exception counts: a driver may raise its library's own errors.
            self._device_fault("device read failed", error, now)
            return
        if measured.shape != (4, 4) or not np.all(np.isfinite(measured)):
            self._device_fault("robot reported a pose that is not finite", None, now)
            return
        with self._lock:
            state = self._compute(now, measured, wrench, arrived, stale)
            self._state = state
            self._cycles += 1
            if not self.moving:
                self._at_rest.set()
        try:
            cell.robot.command(state.pose)
        except Exception as error:
            self._device_fault("robot refused the setpoint", error, now)

    def _device_fault(
        self, what: str, error: BaseException | None, now: float | None = None
    ) -> None:
        """Records a device fault, with or without a primitive running, and brakes."""
        if error is not None:
            text = (
                str(error) if isinstance(error, DeviceError) else f"{type(error).__name__}: {error}"
            )
            what = f"{what}: {text}"
        if now is None:
            try:
                now = self._cell.clock.now()
            except Exception:
                now = math.nan
        with self._lock:
            self._abort_active(now, what, safety=True)

    def _arrived_violation(self, arrived: Sequence[Wrench], backing_off: bool) -> str | None:
        """The first unsafe sample among those that arrived since the last cycle."""
        checked = self._checked_sequence
        if arrived:
            self._checked_sequence = arrived[-1].sequence
            skipped = arrived[0].sequence - checked - 1
            if checked > 0 and skipped > 0:
                return (
                    f"{skipped} force-torque samples went unchecked "
                    f"(after sample {checked}; the sensor no longer holds them)"
                )
        for sample in arrived:
            reason = sample_violation(sample, self._config, backing_off)
            if reason is None:
                self._passed = (sample, backing_off)
                reason = self._repeats.add(sample)
            if reason is not None:
                return f"sample {sample.sequence} at t={sample.timestamp:.4f} s: {reason}"
        return None

    def _latest_violation(
        self, wrench: Wrench | None, stale: bool, backing_off: bool
    ) -> str | None:
        """:func:`safety_violation` of the latest sample, whose values were usually checked
        already (as it arrived, or in an earlier cycle): the rules on values are pure."""
        passed = self._passed
        if not stale and passed is not None and passed[0] is wrench and passed[1] == backing_off:
            return None
        return safety_violation(wrench, stale, self._config, backing_off)

    def _compute(
        self,
        now: float,
        measured: FloatArray,
        wrench: Wrench | None,
        arrived: Sequence[Wrench],
        stale: bool,
    ) -> MotionState:
        previous = self._require_state()
        if self._pending is not None:
            primitive, handle = self._pending
            self._pending = None
            try:
                primitive.begin(previous, self._cycle_time, now)
            except (InputError, TrajectoryError) as error:
                handle._finish(PrimitiveStatus.FAILED, f"{primitive.name} could not start: {error}")
            except Exception as error:
                reason = f"{primitive.name} could not start: {type(error).__name__}: {error}"
                handle._finish(PrimitiveStatus.FAILED, reason, safety=True)
                self._safety_fault = SafetyEvent(now, primitive.name, reason)
            else:
                self._active = (primitive, handle)
                self._brake = None
                self._brake_requested = False
        if self._active is None:
            # Between motions the values still count (the force guard sees only the
            # samples present at its ticks); the first such fault is the one kept.
            violation = self._arrived_violation(arrived, backing_off=False)
            if violation is not None and self._safety_fault is None:
                self._abort_active(now, violation, safety=True)
        else:
            primitive, handle = self._active
            backing_off = primitive.relieves_force
            violation = self._arrived_violation(arrived, backing_off) or self._latest_violation(
                wrench, stale, backing_off
            )
            if violation is not None:
                self._abort_active(now, violation, safety=True)
            else:
                state = self._update_active(now, measured, wrench, previous)
                if state is not None:
                    return state
        try:
            if self._brake_requested:
                self._brake_requested = False
                self._brake = Stop(self._config, name="Brake")
                self._brake.begin(previous, self._cycle_time, now)
            if self._brake is not None:
                state = self._brake.update(measured, wrench, now)
                if self._brake.done:
                    self._brake = None
                return state
        except Exception as error:
            # Last resort when even the ramp cannot be computed: hold the last setpoint.
            self._brake = None
            reason = (
                f"brake ramp failed, holding the last setpoint: {type(error).__name__}: {error}"
            )
            self._safety_fault = SafetyEvent(now, "Brake", reason)
        return MotionState.at_rest(previous.pose)

    def _update_active(
        self, now: float, measured: FloatArray, wrench: Wrench | None, previous: MotionState
    ) -> MotionState | None:
        """Runs the active primitive for one cycle; None when its setpoint is refused."""
        assert self._active is not None
        primitive, handle = self._active
        try:
            state = primitive.update(measured, wrench, now)
        except (InputError, TrajectoryError) as error:
            self._abort_active(now, f"{primitive.name}: {error}", safety=False)
            return None
        except Exception as error:
            # A primitive that crashes leaves no setpoint to trust: a fault, then the brake.
            self._abort_active(now, f"{primitive.name}: {type(error).__name__}: {error}", True)
            return None
        violation = workspace_violation(state.position, self._config)
        if violation is not None:
            self._abort_active(now, f"setpoint refused: {violation}", safety=True)
            return None
        overrun = duration_violation(primitive.name, primitive.metrics.elapsed_s, self._config)
        if overrun is not None and not primitive.done:
            self._abort_active(now, overrun, safety=True)
            return None
        handle._publish(primitive.metrics)
        if primitive.done:
            handle._finish(primitive.status, primitive.reason)
            self._active = None
            if not state.is_at_rest():
                # A primitive that ends while moving may hand back its previous setpoint
                # (it decided before advancing): commanding it would hold the arm for a
                # cycle and let the brake set off again. The brake takes over this cycle.
                self._brake_requested = True
                return None
        return state

    def _abort_active(self, now: float, reason: str, safety: bool) -> None:
        """Fails the active primitive and brakes; a safety fault is recorded even between
        motions (a device that fails while the pose is held is still a fault)."""
        name = "Hold"
        if self._active is not None:
            primitive, handle = self._active
            name = primitive.name
            primitive.abort(PrimitiveStatus.FAILED, reason)
            handle._publish(primitive.metrics)
            handle._finish(PrimitiveStatus.FAILED, reason, safety=safety)
            self._active = None
            self._brake_requested = True
        elif self._brake is not None:
            name = self._brake.name
        if safety:
            self._safety_fault = SafetyEvent(now, name, reason)

    def _enter_realtime(self) -> None:
        priority = self._config.motion.realtime_priority
        if priority == 0:
            return
        try:
            # pid 0 is the calling thread on Linux: only the control thread is raised.
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (AttributeError, OSError) as error:
            _LOG.warning(
                "control loop: SCHED_FIFO %d refused (%s); normal scheduling", priority, error
            )
            return
        with self._lock:
            self._realtime = True

    def _run_wall_time(self) -> None:
        self._enter_realtime()
        period = self._cycle_time
        deadline = time.monotonic()
        while not self._stop_thread.is_set():
            delay = deadline - time.monotonic()
            if delay > 0.0:
                time.sleep(delay)
            woke = time.monotonic()
            try:
                self._cycle()
            except BaseException as error:
                with self._lock:
                    self._thread_error = error
                    self._abort_active(
                        self._cell.clock.now(), f"control thread stopped: {error!r}", True
                    )
                self._at_rest.set()
                raise
            finished = time.monotonic()
            with self._lock:
                self._lateness.append(woke - deadline)
                deadline += period
                if finished > deadline:
                    # This cycle's setpoint left after its period ended; skip the periods
                    # already gone instead of bursting to catch up.
                    lost = 1 + int((finished - deadline) // period)
                    self._missed_deadlines += lost
                    deadline += (lost - 1) * period
                    if deadline < finished:
                        deadline += period
