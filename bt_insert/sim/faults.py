"""Seeded fault injection into the simulated cell, configured by ``sim.faults``.

Every fault enters through a code path the simulated cell already uses, so what is tested
is the executive's real handling of it:

* CAN (``can_drop``, ``can_corrupt``, ``can_reorder``, ``ft_stale``): the simulated RFT
  device sends through :class:`FaultyDeviceBus`, which loses, damages, reorders or
  withholds frames before they reach the real driver on the lockstep bus;
  ``can_bus_error`` fails the whole lockstep channel (``LockstepBus.set_bus_error``), so
  the driver's own ``recv`` raises as on a bus-off.
* Wrench values (``ft_frozen``, ``wrench_saturation``, ``wrench_spike``): the device's
  wrench source repeats a sample, exceeds the sensor's range (the codec saturates and sets
  the overload bits) or adds a spike; ``wrench_nan`` replaces the decoded wrench the driver
  hands out (a NaN cannot cross the int16 wire format).
* MELFA (``melfa_*``): the arm sits behind the loopback controller emulator
  (:mod:`bt_insert.sim.melfa_emulator`), whose replies go wrong as drawn here.
* The camera (``camera_*``): a capture raises like a camera that delivered no frame, or
  its depth image is empty or garbage.
* The scorer (``scorer_timeout``, ``scorer_error``) and background jobs
  (``worker_exception``): the runner wraps its services with :meth:`FaultInjector.
  wrap_scorer` and :meth:`FaultInjector.wrap_job` (the cell's ``service_faults``).

Each kind has its own random stream seeded from ``sim.faults.seed`` (or ``sim.seed``), so
adding a kind never changes when the others strike. A fault strikes an opportunity (a
frame, a sample, a reply, a capture, a query, a job; a control cycle for the lasting
kinds) with probability ``rate`` once the clock has passed ``onset_s``, at most ``count``
times. :class:`SafetyMonitor` watches the truth every cycle for the campaign: the true
contact force against ``safety.max_force_n``, and the arm's jerk and final rest.
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any, TypeVar

import can
import numpy as np

from bt_insert.cell import Camera, CameraIntrinsics, CaptureRegion, Clock, RGBDFrame, Wrench
from bt_insert.config import FAULT_KINDS, LASTING_FAULTS, FaultsConfig
from bt_insert.drivers import rft_protocol as rft
from bt_insert.errors import DeviceError
from bt_insert.geometry import FloatArray
from bt_insert.sim.melfa_emulator import Fault

T = TypeVar("T")

MELFA_FAULTS: dict[str, Fault] = {
    "melfa_lost": Fault.LOST,
    "melfa_late": Fault.LATE,
    "melfa_short": Fault.SHORT,
    "melfa_wrong_counter": Fault.WRONG_COUNTER,
    "melfa_garbage": Fault.GARBAGE,
    "melfa_dropped_pose": Fault.DROPPED_POSE,
}
"""The emulator's reply fault of each ``sim.faults`` MELFA kind."""

_MIN_DEPTH_MM = 280
"""The D435's minimum range: an invalid depth image holds values below it."""


class InjectedFault(RuntimeError):
    """The exception a ``scorer_error`` or ``worker_exception`` fault raises."""


class FaultInjector:
    """Decides when each configured fault strikes and records every hit.

    Thread-safe: the MELFA emulator and the background worker ask from their own threads.

    Args:
        faults: The ``sim.faults`` section.
        seed: Seed of the draws (``sim.faults.seed``, else ``sim.seed``).
        clock: The cell's clock; onsets and durations are on it.
    """

    def __init__(self, faults: FaultsConfig, seed: int, clock: Clock) -> None:
        self.faults = faults
        self.seed = seed
        self._clock = clock
        self._specs = {name: faults.kind(name) for name in faults.active}
        self._rngs = {
            name: np.random.default_rng([seed, index])
            for index, name in enumerate(FAULT_KINDS)
            if name in self._specs
        }
        self._until: dict[str, float] = {}
        self._lock = threading.Lock()
        self.hits: Counter[str] = Counter()
        self.first_hit_s: dict[str, float] = {}

    @property
    def active(self) -> list[str]:
        """The configured kinds."""
        return list(self._specs)

    def strikes(self, kind: str) -> bool:
        """Draws one opportunity of a fault.

        Args:
            kind: A key of :data:`~bt_insert.config.FAULT_KINDS`.

        Returns:
            True when the fault hits this opportunity (the hit is recorded).
        """
        spec = self._specs.get(kind)
        if spec is None:
            return False
        now = self._clock.now()
        with self._lock:
            if now < spec.onset_s or (spec.count and self.hits[kind] >= spec.count):
                return False
            if self._rngs[kind].random() >= spec.rate:
                return False
            self.hits[kind] += 1
            self.first_hit_s.setdefault(kind, round(now, 6))
        return True

    def holding(self, kind: str) -> bool:
        """Whether a lasting fault holds now; draws a new one when none does.

        Args:
            kind: One of :data:`~bt_insert.config.LASTING_FAULTS`.

        Returns:
            True while the fault holds.
        """
        if kind not in self._specs:
            return False
        now = self._clock.now()
        if now < self._until.get(kind, -math.inf):
            return True
        if self.strikes(kind):
            self._until[kind] = now + self._specs[kind].duration_s
            return True
        return False

    def summary(self) -> dict[str, Any]:
        """JSON-friendly record: the configured kinds, their hits and first hit times."""
        return {
            "kinds": self.active,
            "hits": {kind: self.hits[kind] for kind in self.active},
            "first_hit_s": dict(self.first_hit_s),
        }

    # -- the F/T sensor --------------------------------------------------------------

    def wrench_source(
        self, source: Callable[[], FloatArray], model: str
    ) -> Callable[[], FloatArray]:
        """Wraps the simulated sensor's wrench source with the wrench-value faults.

        Args:
            source: The true wrench plus sensor noise, one sample per call.
            model: The sensor model (its range decides what saturates).

        Returns:
            The faulty source.
        """
        frozen: list[FloatArray] = []
        full_scale = rft.INT16_MAX / rft.scale_for_model(model).divider(2)

        def sample() -> FloatArray:
            if self.holding("ft_frozen"):
                if not frozen:
                    frozen.append(np.array(source(), dtype=float))
                return frozen[0].copy()
            frozen.clear()
            wrench = np.array(source(), dtype=float)
            if self.strikes("wrench_saturation"):
                # Past the full scale: the codec saturates the axis and sets its bit.
                wrench[2] = -2.0 * full_scale
            if self.strikes("wrench_spike"):
                wrench[2] -= self.faults.spike_n
            return wrench

        return sample

    def device_bus(
        self, bus: can.BusABC, data_ids: tuple[int, int], host_id: int
    ) -> FaultyDeviceBus:
        """Puts the CAN faults between the simulated sensor and its end of the bus.

        Args:
            bus: The device's end of the lockstep channel.
            data_ids: The sensor's response ids.
            host_id: The host's command id.

        Returns:
            The bus the device sends through.
        """
        return FaultyDeviceBus(bus, self, data_ids, host_id)

    def sensor(self, sensor: Any) -> Any:
        """Wraps the host side of the F/T link with the ``wrench_nan`` fault.

        Args:
            sensor: The driver (a lockstep force-torque sensor).

        Returns:
            The sensor as the cell hands it to the executive.
        """
        return sensor if "wrench_nan" not in self._specs else NaNWrenchSensor(sensor, self)

    # -- the camera ------------------------------------------------------------------

    def camera(self, camera: Camera) -> Camera:
        """Wraps the wrist camera with the camera faults.

        Args:
            camera: The simulated camera.

        Returns:
            The camera the executive sees.
        """
        kinds = ("camera_missing", "camera_empty_depth", "camera_invalid_depth")
        if not any(kind in self._specs for kind in kinds):
            return camera
        return FaultyCamera(camera, self)

    # -- the robot link --------------------------------------------------------------

    def melfa_fault(self, counter: int) -> Fault | None:
        """The emulator's fault for the reply to one move command, if any.

        Args:
            counter: The command's CCount.

        Returns:
            The fault, None for a proper reply.
        """
        for kind, fault in MELFA_FAULTS.items():
            if self.strikes(kind):
                return fault
        return None

    # -- services --------------------------------------------------------------------

    def wrap_scorer(self, scorer: T) -> T:
        """Wraps a scorer with the scorer faults.

        Args:
            scorer: The configured scorer.

        Returns:
            A scorer whose queries time out or raise as drawn.
        """
        if "scorer_timeout" not in self._specs and "scorer_error" not in self._specs:
            return scorer
        return FaultyScorer(scorer, self)  # type: ignore[return-value]

    def wrap_job(self, fn: Callable[..., T]) -> Callable[..., T]:
        """Wraps one background job with the ``worker_exception`` fault.

        Args:
            fn: The job.

        Returns:
            The job, raising :class:`InjectedFault` when the fault strikes it.
        """
        if "worker_exception" not in self._specs:
            return fn

        def job(*args: Any, **kwargs: Any) -> T:
            if self.strikes("worker_exception"):
                raise InjectedFault(f"injected fault in background job {_name(fn)}")
            return fn(*args, **kwargs)

        return job


def _name(fn: Callable[..., Any]) -> str:
    return getattr(fn, "__qualname__", None) or type(fn).__name__


class FaultyDeviceBus(can.BusABC):
    """The simulated sensor's end of the bus, with frame faults and bus errors.

    Sends go through the frame faults; a bus error on the channel costs the device its
    frames (a device cannot report that it could not send), while the host side raises.

    Args:
        bus: The device's end of the lockstep channel.
        injector: Decides the faults.
        data_ids: The sensor's response ids (the first carries the echo byte).
        host_id: The host's command id (never used for a corrupted frame).
    """

    def __init__(
        self,
        bus: can.BusABC,
        injector: FaultInjector,
        data_ids: tuple[int, int],
        host_id: int,
    ) -> None:
        super().__init__(channel=bus.channel_info)
        self.channel_info = f"faulty {bus.channel_info}"
        self._bus = bus
        self._injector = injector
        self._data_ids = data_ids
        self._unknown_id = next(
            i for i in range(0x7FF, 0, -1) if i not in data_ids and i != host_id
        )
        self._held: can.Message | None = None
        self._rng = np.random.default_rng([injector.seed, len(FAULT_KINDS)])

    def step(self) -> None:
        """Starts or ends a bus error; called once per control cycle."""
        set_error = getattr(self._bus, "set_bus_error", None)
        if set_error is None:
            return
        holding = self._injector.holding("can_bus_error")
        set_error("bus-off (injected bus error)" if holding else None)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Sends one frame through the faults."""
        inj = self._injector
        if inj.holding("ft_stale") or inj.strikes("can_drop"):
            return
        if inj.strikes("can_corrupt"):
            msg = self._corrupted(msg)
        if inj.strikes("can_reorder") and self._held is None:
            self._held = msg
            return
        self._put(msg)
        if self._held is not None:
            held, self._held = self._held, None
            self._put(held)

    def _put(self, msg: can.Message) -> None:
        # A bus that is off loses the frame; the host's own reads fail.
        with contextlib.suppress(can.CanOperationError):
            self._bus.send(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            return self._bus.recv(timeout=0), True
        except can.CanOperationError:
            return None, True

    def _corrupted(self, msg: can.Message) -> can.Message:
        # Framing faults only: a bit error inside a frame never passes the CAN CRC.
        data = bytearray(msg.data)
        kinds = 3 if msg.arbitration_id == self._data_ids[0] else 2
        kind = int(self._rng.integers(kinds))
        if kind == 0:
            data = data[: int(self._rng.integers(len(data)))]
            arbitration_id = msg.arbitration_id
        elif kind == 1:
            arbitration_id = self._unknown_id
        else:
            data[0] = next(b for b in range(0xFF, 0, -1) if b not in rft.RESPONSE_ECHOES)
            arbitration_id = msg.arbitration_id
        return can.Message(arbitration_id=arbitration_id, data=bytes(data), is_extended_id=False)

    def shutdown(self) -> None:
        """Shuts the wrapped end down."""
        super().shutdown()
        self._bus.shutdown()


class NaNWrenchSensor:
    """The host side of the F/T link handing out NaN wrenches when the fault strikes.

    Each sample decoded is one opportunity; a hit turns that sample NaN for every reader
    (:meth:`latest` and :meth:`samples_since`).

    Args:
        sensor: The driver.
        injector: Decides the faults.
    """

    def __init__(self, sensor: Any, injector: FaultInjector) -> None:
        self._sensor = sensor
        self._injector = injector
        self._drawn = 0
        self._poisoned: set[int] = set()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sensor, name)

    def poll(self) -> int:
        """Decodes the frames received; draws the fault for every new sample."""
        count = int(self._sensor.poll())
        for sample in self._sensor.samples_since(self._drawn):
            self._drawn = sample.sequence
            if self._injector.strikes("wrench_nan"):
                self._poisoned.add(sample.sequence)
        return count

    def latest(self) -> Wrench | None:
        """The newest sample, NaN when the fault struck it."""
        latest: Wrench | None = self._sensor.latest()
        return None if latest is None else self._poison(latest)

    def samples_since(self, sequence: int) -> list[Wrench]:
        """The held samples after ``sequence``, NaN where the fault struck."""
        return [self._poison(sample) for sample in self._sensor.samples_since(sequence)]

    def _poison(self, sample: Wrench) -> Wrench:
        if sample.sequence not in self._poisoned:
            return sample
        return replace(sample, force=np.full(3, math.nan), torque=np.full(3, math.nan))


class FaultyCamera:
    """The wrist camera with missing frames and empty or invalid depth.

    Args:
        camera: The simulated camera.
        injector: Decides the faults.
    """

    def __init__(self, camera: Camera, injector: FaultInjector) -> None:
        self._camera = camera
        self._injector = injector
        self._rng = np.random.default_rng([injector.seed, len(FAULT_KINDS) + 1])

    def __getattr__(self, name: str) -> Any:
        return getattr(self._camera, name)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Intrinsics of the aligned colour and depth images."""
        return self._camera.intrinsics

    def capture(self, region: CaptureRegion | None = None) -> RGBDFrame:
        """One capture through the faults.

        Args:
            region: What the caller needs of the frame (see :class:`CaptureRegion`).

        Raises:
            DeviceError: When ``camera_missing`` strikes, as a camera whose frame did not
                arrive in time.
        """
        if self._injector.strikes("camera_missing"):
            raise DeviceError("camera: no frame arrived within the timeout (injected fault)")
        frame = self._camera.capture(region)
        if self._injector.strikes("camera_empty_depth"):
            return replace(frame, depth_mm=np.zeros_like(frame.depth_mm))
        if self._injector.strikes("camera_invalid_depth"):
            noise = self._rng.integers(1, _MIN_DEPTH_MM, frame.depth_mm.shape)
            return replace(frame, depth_mm=noise.astype(frame.depth_mm.dtype))
        return frame


class FaultyScorer:
    """A scorer whose queries time out or raise as the faults are drawn.

    A timeout raises what the remote scorer raises when its service does not answer (a
    :class:`~bt_insert.errors.DeviceError`); an error is a bug (:class:`InjectedFault`).

    Args:
        scorer: The configured scorer.
        injector: Decides the faults.
    """

    def __init__(self, scorer: Any, injector: FaultInjector) -> None:
        self._scorer = scorer
        self._injector = injector

    def __getattr__(self, name: str) -> Any:
        return getattr(self._scorer, name)

    def _query(self, what: str) -> None:
        if self._injector.strikes("scorer_timeout"):
            raise DeviceError(f"scorer {self._scorer.name}: {what} timed out (injected fault)")
        if self._injector.strikes("scorer_error"):
            raise InjectedFault(f"scorer {self._scorer.name}: {what} failed (injected fault)")

    def score_holes(self, peg: Any, holes: Sequence[Any]) -> Any:
        """Scores the holes, unless a fault strikes the query."""
        self._query("score_holes")
        return self._scorer.score_holes(peg, holes)

    def score_rotations(self, peg: Any, rotations: Sequence[Any]) -> Any:
        """Ranks the rotations, unless a fault strikes the query."""
        self._query("score_rotations")
        return self._scorer.score_rotations(peg, rotations)


class SafetyMonitor:
    """Watches the truth every cycle: the true force against the limit, and how the arm
    came to rest.

    The *stop ramp* is the episode's last deceleration: the trailing cycles over which
    the arm's speed never rose, up to its final rest. A brake, a cancelled motion and
    the end of the last move all end this way; within it the jerk must stay inside
    ``motion.max_jerk_mm_s3`` (its entry from the motion before included).

    Args:
        cycle_s: Control cycle.
        max_force_n: ``safety.max_force_n``.
        max_jerk_mm_s3: ``motion.max_jerk_mm_s3``.
    """

    def __init__(self, cycle_s: float, max_force_n: float, max_jerk_mm_s3: float) -> None:
        self._dt = cycle_s
        self._max_force = max_force_n
        self._max_jerk = max_jerk_mm_s3
        self._positions: list[tuple[float, float, float]] = []
        self.peak_force_n = 0.0
        self.longest_excursion_cycles = 0
        self._excursion = 0

    def observe(self, true_wrench: FloatArray, position_mm: FloatArray) -> None:
        """Takes one cycle's truth.

        Args:
            true_wrench: The true wrench on the tool (no sensor noise, no sensor faults).
            position_mm: The arm's applied position.
        """
        force = math.sqrt(float(true_wrench[0] ** 2 + true_wrench[1] ** 2 + true_wrench[2] ** 2))
        self.peak_force_n = max(self.peak_force_n, force)
        self._excursion = self._excursion + 1 if force > self._max_force else 0
        self.longest_excursion_cycles = max(self.longest_excursion_cycles, self._excursion)
        self._positions.append(
            (float(position_mm[0]), float(position_mm[1]), float(position_mm[2]))
        )

    def stop_ramp(self) -> tuple[int, float, float]:
        """The stop ramp: its length in cycles, its peak jerk and the final speed.

        Returns:
            ``(cycles, peak jerk mm/s^3, final speed mm/s)``; zeros before four cycles.
        """
        if len(self._positions) < 4:
            return 0, 0.0, 0.0
        p = np.asarray(self._positions)
        speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / self._dt
        # Rounding noise of a resting arm must not end the ramp early.
        slack = 1e-6 + 1e-9 * float(speed.max())
        start = len(speed) - 1
        while start > 0 and speed[start - 1] >= speed[start] - slack:
            start -= 1
        window = p[max(0, start - 2) :]
        jerk = 0.0
        if len(window) >= 4:
            third = np.diff(window, n=3, axis=0) / self._dt**3
            jerk = float(np.linalg.norm(third, axis=1).max())
        return len(speed) - start, jerk, float(speed[-1])

    def summary(self) -> dict[str, Any]:
        """JSON-friendly record of what the monitor saw."""
        cycles, jerk, final_speed = self.stop_ramp()
        return {
            "cycles": len(self._positions),
            "peak_force_n": round(self.peak_force_n, 4),
            "force_limit_n": self._max_force,
            "longest_force_excursion_cycles": self.longest_excursion_cycles,
            "stop_ramp_cycles": cycles,
            "stop_ramp_peak_jerk_mm_s3": round(jerk, 3),
            "jerk_limit_mm_s3": self._max_jerk,
            "final_speed_mm_s": round(final_speed, 6),
            # A jerk-limited ramp is this slow one cycle before it rests.
            "at_rest": final_speed <= self._max_jerk * self._dt**2,
        }


__all__ = [
    "LASTING_FAULTS",
    "MELFA_FAULTS",
    "FaultInjector",
    "FaultyCamera",
    "FaultyDeviceBus",
    "FaultyScorer",
    "InjectedFault",
    "NaNWrenchSensor",
    "SafetyMonitor",
]
