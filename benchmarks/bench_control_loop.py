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

Run: ``.venv/bin/python benchmarks/bench_control_loop.py [--seconds 30]``. The last line is
``cycle_us_spiral=... miss_rate_3500us=... miss_rate_1000us=... jitter_p99_us=...`` for the
default configuration; the jitter is the larger p99 of its two runs.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import numpy as np
import ruckig

from bt_insert.cell import Cell, WallClock, Wrench
from bt_insert.config import Config
from bt_insert.geometry import FloatArray, make_transform, rot_x, rot_z, tool_down_pose
from bt_insert.motion.control_loop import ControlLoop
from bt_insert.motion.primitives import (
    GuardedDescend,
    MoveTo,
    Primitive,
    Retract,
    SpiralSearch,
    Stop,
)
from bt_insert.motion.trajectory import MotionState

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


def wall_clock_run(config: Config, cycle_time: float, seconds: float) -> dict[str, float]:
    """Runs the loop thread with a spiral in contact; returns miss rate and jitter."""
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
        steps = np.linalg.norm(np.diff(np.array(robot.setpoints[-cycles:]), axis=0), axis=1)
        spiral_running = not spiral.done
        realtime = loop.realtime
    finally:
        loop.close()
    return {
        "cycles": float(cycles),
        "miss_rate": missed / max(cycles + missed, 1),
        "jitter_p50_us": float(np.percentile(lateness, 50)),
        "jitter_p99_us": float(np.percentile(lateness, 99)),
        "max_step_mm": float(steps.max()) if steps.size else 0.0,
        "spiral_running": float(spiral_running),
        "realtime": float(realtime),
    }


def print_run(title: str, run: dict[str, float]) -> None:
    """One line per wall-clock run."""
    print(
        f"{title}: {int(run['cycles'])} cycles, miss rate {run['miss_rate']:.5f}, "
        f"jitter p50 {run['jitter_p50_us']:.1f} us p99 {run['jitter_p99_us']:.1f} us, "
        f"largest setpoint step {run['max_step_mm']:.4f} mm, "
        f"spiral still running: {bool(run['spiral_running'])}"
    )


def main(argv: list[str] | None = None) -> None:
    """Runs both parts and prints the summary line last."""
    parser = argparse.ArgumentParser(description="control-loop benchmark")
    parser.add_argument("--seconds", type=float, default=30.0, help="wall-clock run per cycle")
    parser.add_argument(
        "--realtime-seconds", type=float, default=10.0, help="SCHED_FIFO run per cycle"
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
    realtime = config.model_copy(
        update={"motion": config.motion.model_copy(update={"realtime_priority": 50})}
    )
    for cycle_us in (3500, 1000):
        run = wall_clock_run(realtime, cycle_us * 1e-6, args.realtime_seconds)
        if not run["realtime"]:
            print("SCHED_FIFO not permitted here: realtime runs skipped")
            break
        print_run(f"wall clock {cycle_us} us, SCHED_FIFO 50", run)

    jitter_p99 = max(run["jitter_p99_us"] for run in runs.values())
    print(
        f"cycle_us_spiral={compute['SpiralSearch']:.1f} "
        f"miss_rate_3500us={runs[3500]['miss_rate']:.5f} "
        f"miss_rate_1000us={runs[1000]['miss_rate']:.5f} jitter_p99_us={jitter_p99:.1f}"
    )


if __name__ == "__main__":
    main()
