"""Control-loop benchmark: per-cycle compute of each primitive, and the wall-clock loop.

Part 1 drives every primitive against a contact spring (the measured pose is the commanded
one) and times its ``update`` per cycle, against a bare six-axis ruckig update streamed the
same way as the baseline, in thread CPU time (``time.thread_time``, so time lost to other
processes on a shared machine does not count), best of five runs.

Part 2 runs the real :class:`ControlLoop` thread on wall time at 3.5 ms and at 1 ms, each
for ``--seconds`` (30 by default), with a robot that records its setpoints and a sensor
that reads the same spring, while a spiral search runs in contact; it reports the
deadline-miss rate and the wake-up jitter, first with normal scheduling (the default
configuration), then for ``--realtime-seconds`` with ``motion.realtime_priority: 50``
(``SCHED_FIFO``) where the system allows it.

Part 3 repeats the 3.5 ms run for ``--loaded-seconds`` while a thread of this process is
busy on detection and on scoring at real token counts (see :class:`Load`): with the loop
on a thread of this process (it competes for the interpreter lock) and with the loop in a
process of its own (:class:`~bt_insert.motion.loop_process.ProcessControlLoop`), each with
normal scheduling and under ``SCHED_FIFO``.

Run: ``.venv/bin/python benchmarks/bench_control_loop.py [--seconds 30]``. The last line is
``cycle_us_spiral=... miss_rate_3500us=... miss_rate_1000us=... jitter_p99_us=...
miss_rate_3500us_loaded=... miss_rate_3500us_loaded_process=...
miss_rate_3500us_loaded_fifo=... miss_rate_3500us_loaded_process_fifo=...
miss_rate_3500us_bare_floor=...``; the first
four are the unloaded default configuration (the jitter the larger p99 of its two runs),
``loaded`` the loop on a thread of the busy process, ``loaded_process`` in its own, and
``bare_floor`` a loop that only sleeps on the same grid in a process of its own (under
``SCHED_FIFO`` when permitted), measured under the same load: the machine's own floor.
"""

from __future__ import annotations

import argparse
import functools
import math
import multiprocessing
import os
import threading
import time
from collections.abc import Callable

import numpy as np
import ruckig

from bt_insert.cell import Cell, WallClock, Wrench
from bt_insert.config import Config, DetectionConfig
from bt_insert.geometry import FloatArray, make_transform, rot_x, rot_z, tool_down_pose
from bt_insert.motion.control_loop import ControlLoop
from bt_insert.motion.loop_process import MotionDevices, ProcessControlLoop
from bt_insert.motion.primitives import (
    GuardedDescend,
    MoveTo,
    Primitive,
    Retract,
    SpiralSearch,
    Stop,
)
from bt_insert.motion.trajectory import MotionState
from bt_insert.perception.localisation import detect_holes
from bt_insert.perception.segmentation import ClassicalSegmenter

PLATE_Z = 97.0
STIFFNESS_N_PER_MM = 40.0
START = tool_down_pose(0.0, 0.0, 100.0, 0.0)
COMPUTE_CYCLES = 3000
COMPUTE_REPEATS = 5


def spring_wrench(pose: FloatArray, timestamp: float) -> Wrench:
    """Force of a flat plate at ``PLATE_Z`` on the tool, tool frame."""
    penetration = max(0.0, PLATE_Z - float(pose[2, 3]))
    return Wrench(np.array([0.0, 0.0, -STIFFNESS_N_PER_MM * penetration]), np.zeros(3), timestamp)


def time_primitive(
    primitive: Primitive, start: MotionState, cycle_time: float, cycles: int
) -> tuple[float, MotionState]:
    """Mean ``update`` time in microseconds over at most ``cycles`` cycles, and the end state."""
    primitive.begin(start, cycle_time, 0.0)
    pose, t, spent, n = start.pose, 0.0, 0.0, 0
    state = start
    for _ in range(cycles):
        wrench = spring_wrench(pose, t)
        t0 = time.thread_time()
        state = primitive.update(pose, wrench, t)
        spent += time.thread_time() - t0
        n += 1
        pose = state.pose
        t += cycle_time
        if primitive.done:
            break
    return spent / n * 1e6, state


def time_bare_ruckig(cycle_time: float, cycles: int) -> float:
    """Mean time of one six-axis ruckig position update with a streamed target, microseconds."""
    otg = ruckig.Ruckig(6, cycle_time)
    inp = ruckig.InputParameter(6)
    out = ruckig.OutputParameter(6)
    inp.max_velocity = [150.0] * 3 + [1.5] * 3
    inp.max_acceleration = [1000.0] * 3 + [8.0] * 3
    inp.max_jerk = [10000.0] * 3 + [80.0] * 3
    spent = 0.0
    for k in range(cycles):
        angle = 0.01 * k
        t0 = time.thread_time()
        inp.target_position = [5.0 * math.cos(angle), 5.0 * math.sin(angle), 100.0, 0.0, 0.0, 0.0]
        otg.update(inp, out)
        out.pass_to_input(inp)
        spent += time.thread_time() - t0
    return spent / cycles * 1e6


def compute_benchmark(config: Config) -> dict[str, float]:
    """Per-cycle compute of each primitive and of bare ruckig, microseconds."""
    dt = config.cell.cycle_time_s
    n = COMPUTE_CYCLES
    rest = MotionState.at_rest(START)
    far = make_transform(rot_z(1.0) @ rot_x(math.pi - 0.3), [250.0, -150.0, 300.0])
    _, contact = time_primitive(GuardedDescend(config), rest, dt, n)
    contact_z = float(contact.position[2])
    moving = MotionState(START, np.array([120.0, -40.0, 30.0, 0.0, 0.0, 0.5]), np.zeros(6))
    runs: dict[str, Callable[[], float]] = {
        "ruckig": lambda: time_bare_ruckig(dt, n),
        "MoveTo": lambda: time_primitive(MoveTo(far, config), rest, dt, n)[0],
        "GuardedDescend": lambda: time_primitive(GuardedDescend(config), rest, dt, n)[0],
        "SpiralSearch": lambda: time_primitive(SpiralSearch(contact_z, config), contact, dt, n)[0],
        "Retract": lambda: time_primitive(Retract(40.0, config), rest, dt, n)[0],
        "Stop": lambda: time_primitive(Stop(config), moving, dt, n)[0],
    }
    return {name: min(run() for _ in range(COMPUTE_REPEATS)) for name, run in runs.items()}


class RecordingRobot:
    """A robot that takes every setpoint as its measured pose and keeps the stream."""

    def __init__(self, cycle_time: float, pose: FloatArray) -> None:
        self._cycle_time = cycle_time
        self._pose = pose.copy()
        self.setpoints: list[FloatArray] = []

    @property
    def cycle_time(self) -> float:
        """Control cycle in seconds."""
        return self._cycle_time

    def read_pose(self) -> FloatArray:
        """The last setpoint."""
        return self._pose.copy()

    def command(self, T_world_tool: FloatArray) -> None:
        """Records the setpoint's position (enough to check the stream is continuous)."""
        self._pose = np.array(T_world_tool, dtype=float)
        self.setpoints.append(self._pose[:3, 3].copy())

    def stop(self) -> None:
        """Nothing to release."""


class SpringSensor:
    """A force-torque sensor that reads the plate spring at the robot's pose, always fresh."""

    def __init__(self, robot: RecordingRobot, clock: WallClock) -> None:
        self._robot = robot
        self._clock = clock

    def samples_since(self, sequence: int) -> list[Wrench]:
        """The wrench at the current pose, unnumbered."""
        return [self.latest()]

    def latest(self) -> Wrench:
        """The wrench at the current pose."""
        return spring_wrench(self._robot.read_pose(), self._clock.now())

    def bias(self) -> None:
        """Nothing to tare."""

    def clear_bias(self) -> None:
        """Nothing to tare."""

    def is_stale(self, now: float | None = None) -> bool:
        """Never stale."""
        return False

    def close(self) -> None:
        """Nothing to release."""


def spring_devices(cycle_time: float) -> MotionDevices:
    """The recording robot and the spring sensor, opened in the control process."""
    clock = WallClock()
    robot = RecordingRobot(cycle_time, START)
    return MotionDevices(robot, SpringSensor(robot, clock), clock)


class Load:
    """The tree process busy on detection and scoring, in turns, on a background thread.

    Detection is segmentation plus localisation of the 1280x720 overview of
    ``bench_detect``; scoring is the prefix-cached VLM of ``bench_scoring`` at the real
    checkpoint's token counts (730 per image), its cache cleared each time, so every
    round prefills the peg prefix and four holes.
    """

    def __init__(self) -> None:
        import bench_detect
        import bench_scoring
        import torch

        torch.set_num_threads(1)
        _, self._frame = bench_detect.overview_frame()
        self._scorer = bench_scoring.real_geometry_scorer()
        self._peg, self._holes = bench_scoring.views()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.rounds = 0

    def _work(self) -> None:
        config = DetectionConfig()
        while not self._stop.is_set():
            detect_holes(self._frame, ClassicalSegmenter(config), config)
            self._scorer.clear_cache()
            self._scorer.next_token_probabilities(self._peg, self._holes)
            self.rounds += 1

    def __enter__(self) -> Load:
        self._stop.clear()
        self._thread = threading.Thread(target=self._work, name="load", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        assert self._thread is not None
        self._thread.join()


def wall_clock_run(
    config: Config, cycle_time: float, seconds: float, *, process: bool = False
) -> dict[str, float]:
    """Runs the loop with a spiral in contact; returns miss rate and jitter.

    Args:
        config: Configuration (``motion.realtime_priority`` picks the scheduling).
        cycle_time: Control cycle, s.
        seconds: Length of the spiral run.
        process: Run the loop in its own process (:class:`ProcessControlLoop`) rather than
            on a thread of this one.
    """
    robot: RecordingRobot | None = None
    loop: ControlLoop | ProcessControlLoop
    if process:
        loop = ProcessControlLoop(functools.partial(spring_devices, cycle_time), config)
    else:
        clock = WallClock()
        robot = RecordingRobot(cycle_time, START)
        cell = Cell(
            robot=robot,
            camera=None,  # type: ignore[arg-type]  # the control loop never uses the camera
            ft_sensor=SpringSensor(robot, clock),
            clock=clock,
            T_tool_camera=np.eye(4),
        )
        loop = ControlLoop(cell, config)
    loop.start()
    try:
        descend = loop.run(GuardedDescend(config))
        if not descend.wait(10.0) or descend.metrics.contact_height_mm is None:
            raise RuntimeError(f"contact not reached: {descend.status} {descend.reason}")
        start_cycles, start_missed = loop.cycles, loop.missed_deadlines
        skip = len(loop.wakeup_lateness_s())
        spiral = loop.run(SpiralSearch(descend.metrics.contact_height_mm, config))
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and not spiral.done:
            time.sleep(0.1)
        cycles = loop.cycles - start_cycles
        missed = loop.missed_deadlines - start_missed
        lateness = loop.wakeup_lateness_s()[skip:] * 1e6
        spiral_running = not spiral.done
        realtime = loop.realtime
    finally:
        loop.close()
    steps = np.zeros(0)
    if robot is not None:
        steps = np.linalg.norm(np.diff(np.array(robot.setpoints[-cycles:]), axis=0), axis=1)
    return {
        "cycles": float(cycles),
        "miss_rate": missed / max(cycles + missed, 1),
        "jitter_p50_us": float(np.percentile(lateness, 50)),
        "jitter_p99_us": float(np.percentile(lateness, 99)),
        "max_step_mm": float(steps.max()) if steps.size else float("nan"),
        "spiral_running": float(spiral_running),
        "realtime": float(realtime),
    }


def print_run(title: str, run: dict[str, float]) -> None:
    """One line per wall-clock run."""
    step = run["max_step_mm"]
    print(
        f"{title}: {int(run['cycles'])} cycles, miss rate {run['miss_rate']:.5f}, "
        f"jitter p50 {run['jitter_p50_us']:.1f} us p99 {run['jitter_p99_us']:.1f} us, "
        f"largest setpoint step {'n/a' if math.isnan(step) else f'{step:.4f} mm'}, "
        f"spiral still running: {bool(run['spiral_running'])}"
    )


def _sleep_on_grid(cycle_time: float, seconds: float, priority: int) -> float:
    # A loop that does nothing but wake on the grid: runs in a process of its own.
    if priority:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    periods = int(seconds / cycle_time)
    missed = 0
    deadline = time.monotonic()
    for _ in range(periods):
        deadline += cycle_time
        delay = deadline - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)
        if time.monotonic() - deadline > cycle_time:
            missed += 1
    return missed / periods


def bare_floor(cycle_time: float, seconds: float, priority: int) -> float:
    """Miss rate of a bare sleep loop in its own process: the floor the machine sets.

    No work, no lock, no other thread: what remains are the wake-ups the operating system
    (and, in a virtual machine, the hypervisor) delivers more than a period late.
    """
    context = multiprocessing.get_context("spawn")
    with context.Pool(1) as pool:
        return float(pool.apply(_sleep_on_grid, (cycle_time, seconds, priority)))


def with_realtime(config: Config) -> Config:
    """The configuration with the loop thread under SCHED_FIFO 50."""
    return config.model_copy(
        update={"motion": config.motion.model_copy(update={"realtime_priority": 50})}
    )


def main(argv: list[str] | None = None) -> None:
    """Runs every part and prints the summary line last."""
    parser = argparse.ArgumentParser(description="control-loop benchmark")
    parser.add_argument("--seconds", type=float, default=30.0, help="wall-clock run per cycle")
    parser.add_argument(
        "--realtime-seconds", type=float, default=10.0, help="SCHED_FIFO run per cycle"
    )
    parser.add_argument(
        "--loaded-seconds", type=float, default=20.0, help="each run with the tree process busy"
    )
    args = parser.parse_args(argv)
    config = Config()

    compute = compute_benchmark(config)
    baseline = compute["ruckig"]
    print(f"bare ruckig 6-axis update: {baseline:.1f} us/cycle (baseline, best of 5)")
    for name, value in compute.items():
        if name != "ruckig":
            print(f"{name:>15}: {value:7.1f} us/cycle  ratio {value / baseline:5.1f}x")

    runs: dict[int, dict[str, float]] = {}
    for cycle_us in (3500, 1000):
        runs[cycle_us] = wall_clock_run(config, cycle_us * 1e-6, args.seconds)
        print_run(f"wall clock {cycle_us} us, normal scheduling", runs[cycle_us])
    fifo_permitted = True
    for cycle_us in (3500, 1000):
        run = wall_clock_run(with_realtime(config), cycle_us * 1e-6, args.realtime_seconds)
        if not run["realtime"]:
            print("SCHED_FIFO not permitted here: realtime runs skipped")
            fifo_permitted = False
            break
        print_run(f"wall clock {cycle_us} us, SCHED_FIFO 50", run)

    loaded: dict[str, dict[str, float]] = {}
    with Load() as load:
        for name, process, realtime in (
            ("thread", False, False),
            ("thread_fifo", False, True),
            ("process", True, False),
            ("process_fifo", True, True),
        ):
            if realtime and not fifo_permitted:
                continue
            chosen = with_realtime(config) if realtime else config
            loaded[name] = wall_clock_run(chosen, 0.0035, args.loaded_seconds, process=process)
            where = "in its own process" if process else "on a thread of the busy process"
            scheduling = "SCHED_FIFO 50" if realtime else "normal scheduling"
            print_run(f"loaded, 3500 us, loop {where}, {scheduling}", loaded[name])
        floor = bare_floor(0.0035, args.loaded_seconds, 50 if fifo_permitted else 0)
        print(
            f"loaded, 3500 us, a bare sleep loop in its own process "
            f"({'SCHED_FIFO 50' if fifo_permitted else 'normal scheduling'}): miss rate "
            f"{floor:.5f} (the floor this machine sets)"
        )
    print(f"load: {load.rounds} rounds of detection plus scoring ran meanwhile")

    jitter_p99 = max(run["jitter_p99_us"] for run in runs.values())
    fifo = (
        f"miss_rate_3500us_loaded_fifo={loaded['thread_fifo']['miss_rate']:.5f} "
        f"miss_rate_3500us_loaded_process_fifo={loaded['process_fifo']['miss_rate']:.5f}"
        if fifo_permitted
        else "sched_fifo=not_permitted"
    )
    print(
        f"cycle_us_spiral={compute['SpiralSearch']:.1f} "
        f"miss_rate_3500us={runs[3500]['miss_rate']:.5f} "
        f"miss_rate_1000us={runs[1000]['miss_rate']:.5f} jitter_p99_us={jitter_p99:.1f} "
        f"miss_rate_3500us_loaded={loaded['thread']['miss_rate']:.5f} "
        f"miss_rate_3500us_loaded_process={loaded['process']['miss_rate']:.5f} {fifo} "
        f"miss_rate_3500us_bare_floor={floor:.5f}"
    )


if __name__ == "__main__":
    main()
