"""Fail safe on every fault: devices failing mid-motion and between motions, NaN samples,
clean-up that fails, exceptions in hooks, signals, services that are down.

Faults are injected by wrapping the simulated cell's own robot and force-torque sensor,
so everything else (control loop, tree, runner, files) runs as in a real episode. Each
test checks the three promises: a non-zero documented exit code with the reason, the
robot braked to rest, every status file written.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from three_holes import three_holes_config

from bt_insert.behaviours.context import Context
from bt_insert.cell import Wrench
from bt_insert.config import Config
from bt_insert.errors import DeviceError, Outcome
from bt_insert.factory import build_cell
from bt_insert.geometry import FloatArray, make_transform
from bt_insert.motion.control_loop import ControlLoop, safety_violation
from bt_insert.motion.primitives import MoveTo, PrimitiveStatus
from bt_insert.runner import EpisodeResult, build_services, run_tree
from bt_insert.sim.robot import SimRobot
from bt_insert.trees.insertion import create_root

STATUS_FILES = ("ticks.jsonl", "tree.dot", "tree.txt", "tree.svg", "tree.png", "summary.json")


class FaultyRobot:
    """The simulated arm, with command failures switched on and off by the test."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.failing: Callable[[], BaseException | None] | None = None
        self.commands_after_failure = 0
        self.stops = 0

    @property
    def cycle_time(self) -> float:
        return float(self.inner.cycle_time)

    def read_pose(self) -> FloatArray:
        return np.asarray(self.inner.read_pose())

    def command(self, T_world_tool: FloatArray) -> None:
        error = None if self.failing is None else self.failing()
        if error is not None:
            self.commands_after_failure += 1
            raise error
        self.inner.command(T_world_tool)

    def stop(self) -> None:
        self.stops += 1
        self.inner.stop()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


class FaultySensor:
    """The simulated cell's F/T driver, with NaN samples or read errors on demand."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.nan = False
        self.error: Callable[[], BaseException] | None = None

    def latest(self) -> Wrench | None:
        if self.error is not None:
            raise self.error()
        sample = self.inner.latest()
        if self.nan and sample is not None:
            return Wrench(np.full(3, math.nan), np.zeros(3), sample.timestamp)
        return sample

    def samples_since(self, sequence: int) -> list[Wrench]:
        if self.error is not None:
            raise self.error()
        samples: list[Wrench] = self.inner.samples_since(sequence)
        if self.nan:
            return [replace(s, force=np.full(3, math.nan)) for s in samples]
        return samples

    def is_stale(self, now: float | None = None) -> bool:
        return bool(self.inner.is_stale(now))

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def faulty_context(config: Config) -> tuple[Context, FaultyRobot, FaultySensor]:
    cell = build_cell(config)
    robot, sensor = FaultyRobot(cell.robot), FaultySensor(cell.ft_sensor)
    cell.robot, cell.ft_sensor = robot, sensor  # type: ignore[assignment]
    return build_services(config, cell), robot, sensor


def summary_of(out: Path) -> dict[str, Any]:
    for name in STATUS_FILES:
        assert (out / name).is_file(), f"{name} missing"
    data: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return data


def braked(context: Context) -> bool:
    """The control loop's last setpoint is at rest and nothing is left running."""
    return not context.loop.moving and context.loop.commanded.is_at_rest()


def run(
    config: Config, out: Path, on_tick: Callable[[int], None], context: Context | None = None
) -> tuple[EpisodeResult, Context]:
    context = context or build_services(config, build_cell(config))
    return run_tree(create_root(config), context, out, on_tick=on_tick), context


# -- 1. a robot fault after the last motion ------------------------------------------------


def test_a_robot_fault_while_no_primitive_runs_is_recorded() -> None:
    config = three_holes_config()
    context, robot, _ = faulty_context(config)
    loop = context.loop
    loop.start()
    try:
        loop.step(5)
        robot.failing = lambda: DeviceError("MELFA 10.0.0.1:10000: streaming stopped")
        loop.step(1)
        event = loop.safety_fault
        assert event is not None
        assert "robot refused the setpoint" in event.reason and "streaming stopped" in event.reason
    finally:
        robot.failing = None
        loop.close()
        context.cell.close()


@pytest.mark.episode
def test_a_robot_fault_after_the_last_motion_fails_the_episode(tmp_path: Path) -> None:
    # The link dies in the hold cycles right after the spiral found the hole, before the
    # tree verifies the insertion: no primitive is running, yet it is a fault.
    config = three_holes_config()
    context, robot, _ = faulty_context(config)
    root = create_root(config)
    spiral = next(node for node in root.iterate() if node.name == "Spiral 1 1")
    fault = DeviceError("MELFA: no valid reply to 2 consecutive commands; streaming stopped")

    def after_the_spiral() -> BaseException | None:
        handle = spiral.handle
        done = handle is not None and handle.status is PrimitiveStatus.SUCCEEDED
        return fault if done else None

    robot.failing = after_the_spiral
    result = run_tree(root, context, tmp_path)
    assert robot.commands_after_failure > 0
    assert result.outcome == Outcome.SAFETY_ABORT, result.reason
    assert "streaming stopped" in result.reason
    summary = summary_of(tmp_path)
    assert summary["exit_code"] == 3 and summary["outcome"] == "safety_abort"
    assert robot.stops >= 1


# -- 2. NaN and inf against the safety checks ---------------------------------------------


@pytest.mark.parametrize(
    ("force", "torque"),
    [
        ((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0)),
        ((0.0, 0.0, math.inf), (0.0, 0.0, 0.0)),
        ((0.0, 0.0, 0.0), (0.0, math.nan, 0.0)),
    ],
)
def test_non_finite_samples_violate_the_safety_rules(
    force: tuple[float, ...], torque: tuple[float, ...]
) -> None:
    sample = Wrench(np.array(force), np.array(torque), 0.0)
    for backing_off in (False, True):
        reason = safety_violation(sample, False, Config(), backing_off=backing_off)
        assert reason is not None and "not finite" in reason


def test_backing_off_raises_the_force_limit_but_never_ignores_an_overload() -> None:
    config = Config()
    jammed = Wrench(np.array([0.0, 0.0, 25.0]), np.zeros(3), 0.0)
    assert "above safety.max_force_n 15.00 N" in (safety_violation(jammed, False, config) or "")
    assert safety_violation(jammed, False, config, backing_off=True) is None
    collision = Wrench(np.array([0.0, 0.0, 40.0]), np.zeros(3), 0.0)
    reason = safety_violation(collision, False, config, backing_off=True)
    assert reason == "force 40.00 N above 2 x safety.max_force_n 30.00 N while backing off"
    # A saturated axis cannot tell the force at all: like NaN, never exempt.
    saturated = Wrench(np.array([0.0, 0.0, 5.0]), np.zeros(3), 0.0, overload=("Fz",))
    for backing_off in (False, True):
        reason = safety_violation(saturated, False, config, backing_off=backing_off)
        assert reason == "force-torque sensor overload on Fz"


@pytest.mark.episode
def test_a_nan_wrench_mid_motion_halts_and_writes_every_file(tmp_path: Path) -> None:
    config = three_holes_config()
    context, _, sensor = faulty_context(config)

    def nan_during_the_first_move(tick: int) -> None:
        if tick == 40:
            assert context.loop.moving
            sensor.nan = True

    result, _ = run(config, tmp_path, nan_during_the_first_move, context)
    assert result.outcome == Outcome.SAFETY_ABORT, result.reason
    assert "not finite" in result.reason
    assert summary_of(tmp_path)["exit_code"] == 3
    assert braked(context)


@pytest.mark.episode
def test_a_can_error_from_the_sensor_is_a_device_fault(tmp_path: Path) -> None:
    # python-can raises its own CanError, not our DeviceError: it must still brake the arm.
    config = three_holes_config()
    context, _, sensor = faulty_context(config)

    def bus_error(tick: int) -> None:
        if tick == 40:
            sensor.error = lambda: can.CanOperationError("bus-off")

    result, _ = run(config, tmp_path, bus_error, context)
    assert result.outcome == Outcome.SAFETY_ABORT, result.reason
    assert "CanOperationError: bus-off" in result.reason
    assert summary_of(tmp_path)["exit_code"] == 3


def test_a_primitive_that_crashes_brakes_and_is_a_fault() -> None:
    config = three_holes_config()
    cell = build_cell(config)
    loop = ControlLoop(cell, config)
    loop.start()
    try:
        move = MoveTo(cell.robot.read_pose() @ make_transform(translation=[0.0, 0.0, 60.0]), config)
        handle = loop.run(move)
        loop.step(30)

        def crash(*args: object) -> None:
            raise ZeroDivisionError("division by zero in a primitive")

        move.update = crash  # type: ignore[method-assign]
        loop.step(1)
        assert handle.status is PrimitiveStatus.FAILED and handle.safety
        assert loop.safety_fault is not None
        assert "ZeroDivisionError" in loop.safety_fault.reason
        for _ in range(200):
            loop.step(1)
        assert not loop.moving
    finally:
        loop.close()
        cell.close()


# -- 3. status files on every path out ----------------------------------------------------


@pytest.mark.episode
def test_a_failing_clean_up_still_closes_the_cell_and_writes_every_file(tmp_path: Path) -> None:
    config = three_holes_config()
    context, robot, _ = faulty_context(config)
    closed: list[str] = []
    context.cell.closers.append(lambda: closed.append("cell"))
    real_close = context.loop.close

    def failing_close() -> None:
        real_close()
        raise RuntimeError("control loop close failed")

    context.loop.close = failing_close  # type: ignore[method-assign]
    result, _ = run(config, tmp_path, lambda tick: None, context)
    assert closed == ["cell"]
    assert robot.stops >= 2  # by the loop, then by the runner after the loop failed
    assert result.outcome == Outcome.ERROR
    assert "control loop close failed" in result.reason
    summary = summary_of(tmp_path)
    assert summary["exit_code"] == 4 and "RuntimeError" in summary["error"]


@pytest.mark.episode
def test_without_graphviz_the_summary_is_still_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import bt_insert.status.render

    monkeypatch.setattr(bt_insert.status.render.shutil, "which", lambda name: None)
    result, _ = run(three_holes_config(), tmp_path, lambda tick: None)
    assert result.outcome == Outcome.INSERTED, result.reason
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["exit_code"] == 0
    assert any("graphviz" in warning for warning in summary["warnings"])
    assert (tmp_path / "tree.dot").is_file() and (tmp_path / "tree.txt").is_file()


@pytest.mark.episode
def test_an_exception_in_a_tick_hook_is_reported_not_summarised_as_not_inserted(
    tmp_path: Path,
) -> None:
    config = three_holes_config()

    def hook(tick: int) -> None:
        if tick == 30:
            raise ValueError("hook exploded")

    result, context = run(config, tmp_path, hook)
    assert result.outcome == Outcome.ERROR
    assert "ValueError: hook exploded" in result.reason
    summary = summary_of(tmp_path)
    assert summary["outcome"] == "error" and summary["exit_code"] == 4
    assert "hook exploded" in summary["error"] and "Traceback" in summary["error"]
    assert braked(context)


def test_a_run_that_cannot_build_its_cell_still_writes_its_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from bt_insert.cli import main

    code = main(["run", "--scene", "printed", "--peg", "vga", "--out", str(tmp_path)])
    assert code == 2 and "vga" in capsys.readouterr().err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["exit_code"] == 2 and summary["outcome"] == "bad_input"
    assert "vga" in summary["reason"] and summary["ticks"] == 0


class CrashingScorer:
    """A scorer with a bug: every hole query raises."""

    name = "crashing"

    def score_holes(self, peg: object, holes: object) -> list[object]:
        raise ZeroDivisionError("bug in a scorer")

    def score_rotations(self, peg: object, rotations: object) -> list[object]:
        raise ZeroDivisionError("bug in a scorer")


@pytest.mark.episode
def test_a_bug_in_a_background_job_fails_its_behaviour_and_is_reported(tmp_path: Path) -> None:
    # A behaviour's own exception fails that behaviour (the tree may go on with the next
    # hypothesis); it is never a success, and the summary names it.
    config = three_holes_config()
    context = build_services(config, build_cell(config))
    context.scorer = CrashingScorer()  # type: ignore[assignment]
    result, _ = run(config, tmp_path, lambda tick: None, context)
    assert result.outcome == Outcome.NOT_INSERTED
    summary = summary_of(tmp_path)
    assert summary["exit_code"] == 1
    (error,) = summary["behaviour_errors"]
    assert error["behaviour"] == "Rank Holes" and error["exception"] == "ZeroDivisionError"
    assert braked(context)


# -- 4. signals ---------------------------------------------------------------------------


def test_stop_requests_note_sighup_as_a_hang_up_and_restore_the_handlers() -> None:
    from bt_insert.interrupts import StopRequests

    before = {signum: signal.getsignal(signum) for signum in (signal.SIGHUP, signal.SIGTERM)}
    with StopRequests() as stops:
        os.kill(os.getpid(), signal.SIGHUP)
        os.kill(os.getpid(), signal.SIGTERM)  # the first signal counts
    assert stops.outcome == Outcome.HANGUP and int(Outcome.HANGUP) == 129
    assert Outcome.HANGUP.label == "interrupted" and Outcome.HANGUP.stop_signal == "SIGHUP"
    assert Outcome.stopped_by("SIGHUP") == Outcome.HANGUP
    assert Outcome.SAFETY_ABORT.stop_signal is None
    assert {signum: signal.getsignal(signum) for signum in before} == before
    # Under nohup SIGHUP is ignored, and a hang-up must not stop the run.
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with StopRequests() as stops:
            os.kill(os.getpid(), signal.SIGHUP)
        assert not stops.requested
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, before[signal.SIGHUP])


@pytest.mark.episode
@pytest.mark.parametrize(
    ("signum", "outcome"), [(signal.SIGINT, Outcome.INTERRUPTED), (signal.SIGHUP, Outcome.HANGUP)]
)
def test_a_stop_signal_brakes_to_rest_along_a_ramp_and_keeps_the_tree_as_it_was(
    tmp_path: Path, signum: signal.Signals, outcome: Outcome
) -> None:
    config = three_holes_config(sim__record_trajectory=200_000)
    cell = build_cell(config)
    context = build_services(config, cell)
    speed_at_signal: list[float] = []

    def interrupt(tick: int) -> None:
        if tick == 40:
            speed_at_signal.append(float(np.linalg.norm(context.loop.commanded.velocity[:3])))
            os.kill(os.getpid(), signum)

    result, _ = run(config, tmp_path, interrupt, context)
    assert result.outcome == outcome and int(result.outcome) == 128 + signum
    summary = summary_of(tmp_path)
    assert summary["outcome"] == "interrupted" and summary["exit_code"] == 128 + signum
    assert signal.Signals(signum).name in summary["reason"]
    # The final files show the tree as it was when the signal came, not reset to INVALID.
    final = (tmp_path / "ticks.jsonl").read_text().splitlines()[-1]
    statuses = {node["status"] for node in json.loads(final)["behaviours"].values()}
    assert "RUNNING" in statuses
    assert "[*]" in (tmp_path / "tree.txt").read_text()
    # A jerk-limited ramp to rest, not a freeze: it moved on after the signal.
    assert speed_at_signal[0] > 10.0
    assert isinstance(cell.robot, SimRobot)
    setpoints = np.array([pose[:3, 3] for _, pose in cell.robot.trajectory])
    dt = cell.robot.cycle_time
    jerk = np.diff(setpoints, n=3, axis=0) / dt**3
    jerk_limit = max(config.motion.max_jerk_mm_s3, config.motion.transit.max_jerk_mm_s3)
    assert np.linalg.norm(jerk, axis=1).max() <= jerk_limit * 1.001
    assert braked(context)


def _await_motion(process: subprocess.Popen[bytes], out: Path) -> None:
    """Returns once the episode is under way: its first motions are logged."""
    log = out / "ticks.jsonl"
    deadline = time.monotonic() + 600.0  # a bound on a hung start, not on speed
    while not (log.is_file() and log.read_text().count("\n") >= 20):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)


@pytest.mark.episode
def test_sigterm_on_the_command_line_exits_143_with_every_file(tmp_path: Path) -> None:
    out = tmp_path / "out"
    process = subprocess.Popen(
        [sys.executable, "-m", "bt_insert.cli", "run", "--seed", "0", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        _await_motion(process, out)
        process.send_signal(signal.SIGTERM)
        stdout, stderr = process.communicate(timeout=120.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 143, stderr.decode()
    assert b"Traceback" not in stderr
    assert b"interrupted by SIGTERM" in stdout
    summary = summary_of(out)
    assert summary["outcome"] == "interrupted" and summary["exit_code"] == 143


@pytest.mark.episode
def test_a_hang_up_of_the_terminal_exits_129_with_every_file(tmp_path: Path) -> None:
    import pty

    out = tmp_path / "out"
    # The run's console is a terminal that then goes away, as when an SSH connection drops:
    # writes to it fail with EIO from then on, and the run gets SIGHUP.
    master, terminal = pty.openpty()
    process = subprocess.Popen(
        [sys.executable, "-m", "bt_insert.cli", "run", "--seed", "0", "-q", "--out", str(out)],
        stdout=terminal,
        stderr=terminal,
    )
    os.close(terminal)
    try:
        _await_motion(process, out)
        os.close(master)
        process.send_signal(signal.SIGHUP)
        process.wait(timeout=600.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 129
    summary = summary_of(out)
    assert summary["outcome"] == "interrupted" and summary["exit_code"] == 129
    assert "interrupted by SIGHUP; robot braked to rest" in summary["reason"]


# -- 10. an unreachable service is a fault, not "not inserted" ----------------------------


@pytest.mark.episode
def test_an_unreachable_remote_scorer_during_run_exits_3(tmp_path: Path) -> None:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]  # closed once the block ends: connections are refused
    config = three_holes_config(
        scoring__scorer="remote",
        scoring__remote__url=f"http://127.0.0.1:{port}/v1",
        scoring__remote__retries=0,
        scoring__remote__timeout_s=2.0,
    )
    result, context = run(config, tmp_path, lambda tick: None)
    assert result.outcome == Outcome.SAFETY_ABORT, result.reason
    assert "remote scorer" in result.reason
    assert summary_of(tmp_path)["exit_code"] == 3
    assert braked(context)


def test_exit_codes_are_documented() -> None:
    readme = (Path(__file__).parents[1] / "README.md").read_text()
    for outcome in Outcome:
        assert f"| {int(outcome)} |" in readme, f"exit code {int(outcome)} not in the README"
