"""Taring the force-torque sensor: the judgement, the behaviour on the simulated cell, and
whole episodes with the sensor's offset and payload (realistic preset) tared or not."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import py_trees
import pytest

from bt_insert.behaviours.tare import Tare
from bt_insert.cli import main
from bt_insert.config import Config, FTSensorConfig, with_overrides
from bt_insert.ft_model import STANDARD_GRAVITY
from bt_insert.geometry import tool_down_pose
from bt_insert.motion.primitives import MoveTo
from bt_insert.sim.errors import draw_cell_errors
from bt_insert.tare import judge_tare
from bt_insert.testing import simulated_context, tick_until_done

RNG = np.random.default_rng(0)


def window(mean: list[float], sigma: float = 0.01, n: int = 40) -> np.ndarray:
    noise = RNG.normal(0.0, sigma, (n, 6))
    noise[:, 3:] *= 0.05
    return np.asarray(mean, dtype=float) + noise


def test_a_clean_tare_records_what_it_removed() -> None:
    cfg = FTSensorConfig()
    record = judge_tare("T", 1.0, cfg, window([1, 4, 8, 0.1, 0, 0]), window([0] * 6), since_s=None)
    assert record.fault is None and record.samples == 40
    assert record.offset_removed is not None
    np.testing.assert_allclose(record.offset_removed, [1, 4, 8, 0.1, 0, 0], atol=0.01)
    assert max(abs(v) for v in record.residual) < 0.01
    assert record.to_dict()["mode"] == "auto"


@pytest.mark.parametrize(
    ("after", "sigma", "match"),
    [
        ([0.5, 0, 0, 0, 0, 0], 0.01, "tare_max_residual_n"),
        ([0, 0, 0, 0, 0.05, 0], 0.01, "tare_max_residual_nm"),
        ([0, 0, 0, 0, 0, 0], 0.3, "not still"),
    ],
)
def test_a_tare_that_leaves_a_load_or_moves_is_a_fault(
    after: list[float], sigma: float, match: str
) -> None:
    record = judge_tare(
        "T", 1.0, FTSensorConfig(), window([0] * 6), window(after, sigma), since_s=None
    )
    assert record.fault is not None and match in record.fault


def test_a_later_tare_may_only_remove_drift() -> None:
    cfg = FTSensorConfig()
    load = window([0, 0, 2.0, 0, 0, 0])
    assert judge_tare("T", 1.0, cfg, load, window([0] * 6), since_s=None).fault is None
    record = judge_tare("T", 1.0, cfg, load, None, since_s=30.0)
    assert record.fault is not None and "tare_max_change_n" in record.fault
    assert record.offset_removed is None  # nothing was tared
    # Ten minutes after the previous tare, 2 N is drift (tare_max_drift_n_per_min).
    assert judge_tare("T", 1.0, cfg, load, window([0] * 6), since_s=600.0).fault is None
    unchecked = cfg.model_copy(update={"tare_max_change_n": None})
    assert judge_tare("T", 1.0, unchecked, load, window([0] * 6), since_s=30.0).fault is None


def test_with_the_tare_off_the_reading_itself_must_be_zero() -> None:
    off = FTSensorConfig(tare="off")
    assert (
        judge_tare("T", 1.0, off, window([0.05, 0, 0, 0, 0, 0]), None, since_s=None).fault is None
    )
    record = judge_tare("T", 1.0, off, window([0, 0, 7.8, 0, 0, 0]), None, since_s=None)
    assert record.fault is not None and "cell.ft.tare off" in record.fault
    assert "ft-calibrate" in record.fault and record.offset_removed is None
    empty = judge_tare("T", 1.0, off, np.zeros((0, 6)), None, since_s=None)
    assert empty.fault is not None and "no force-torque sample" in empty.fault


def test_the_behaviour_removes_the_start_up_offset_and_the_payload() -> None:
    config = with_overrides(Config(), {"sim.seed": 5})
    truth = draw_cell_errors(config.sim, config.cell.cycle_time_s).ft.payload
    with simulated_context(config) as context:
        tare = Tare("Tare At Start")
        tick_until_done(tare, context)
        assert tare.status == py_trees.common.Status.SUCCESS, tare.feedback_message
        (record,) = context.tares
        # Tool pointing down: the weight pulls along the tool's +z.
        weight = np.array([0.0, 0.0, truth.mass_kg * STANDARD_GRAVITY])
        expected = np.array(truth.force_offset_n) + weight
        assert record.offset_removed is not None
        np.testing.assert_allclose(record.offset_removed[:3], expected, atol=0.05)
        assert max(abs(v) for v in record.residual[:3]) < 0.05
        latest = context.cell.ft_sensor.latest()
        assert latest is not None and latest.force_norm < 0.1


def test_a_load_during_the_tare_fails_it() -> None:
    with simulated_context(Config()) as context:
        tare = Tare("Tare 1 1")
        tree = py_trees.trees.BehaviourTree(tare)
        tree.setup(context=context)
        for _ in range(200):
            tree.tick()
            if tare.status != py_trees.common.Status.RUNNING:
                break
            if tare._phase == "after":
                context.cell.ground_truth.inject_force(0.6, duration_s=10.0)
            context.loop.step(context.config.cycles_per_tick)
        assert tare.status == py_trees.common.Status.FAILURE
        assert "tare_max_residual_n" in tare.feedback_message
        assert context.errors[-1].device_fault and context.tares[-1].fault is not None


def test_a_moving_arm_is_not_tared() -> None:
    with simulated_context(Config()) as context:
        start = context.cell.robot.read_pose()
        target = tool_down_pose(*(start[:3, 3] + [0.0, 0.0, 50.0]))
        context.loop.run(MoveTo(target, context.config))
        context.loop.step(5)
        tare = Tare("Tare Beside 1")
        tick_until_done(tare, context)
        assert tare.status == py_trees.common.Status.FAILURE
        assert "moving" in tare.feedback_message


def _episode(tmp_path: Path, name: str, settings: str) -> dict:
    config = tmp_path / f"{name}.yaml"
    config.write_text(settings)
    out = tmp_path / name
    argv = ["run", "--cell", "sim", "--config", str(config), "--scene", "nuc-backpanel"]
    code = main([*argv, "--peg", "hdmi", "--seed", "0", "--out", str(out), "--quiet"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_code"] == code
    return summary


@pytest.mark.episode
def test_a_realistic_episode_needs_the_tare(tmp_path: Path) -> None:
    # The realistic preset's sensor reads its start-up offset and the gripper's weight.
    off = _episode(tmp_path, "off", "cell:\n  ft:\n    tare: 'off'\n")
    assert off["exit_code"] == 3 and "cell.ft.tare off" in off["reason"]
    assert off["tares"][0]["fault"] and off["attempts"] == []
    auto = _episode(tmp_path, "auto", "sim:\n  preset: realistic\n")
    assert auto["exit_code"] == 0, auto["reason"]
    where = [t["where"] for t in auto["tares"]]
    assert where[0] == "Tare At Start" and "Tare Beside 1" in where and "Tare 1 1" in where
    assert all(t["fault"] is None for t in auto["tares"])
    first = auto["tares"][0]["offset_removed"]
    assert first[2] == pytest.approx(0.8 * STANDARD_GRAVITY, abs=3 * 2.0)
