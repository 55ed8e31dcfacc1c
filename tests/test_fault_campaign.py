"""The fault injector (``sim.faults``) and the fault campaign (``bt-insert eval faults``).

Faults enter through the simulated cell's real paths (CAN frames, the lockstep bus, the
sensor's samples, the MELFA emulator, the camera, the scorer, background jobs); the
episodes here check the executive's documented outcome for each, against the truth.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from three_holes import THREE_HOLES, three_holes_config

from bt_insert.cell import VirtualClock, Wrench
from bt_insert.config import FAULT_KINDS, FaultsConfig, config_from_dict
from bt_insert.errors import ConfigError, Outcome
from bt_insert.eval.faults import (
    PERCEPTION_FAULTS,
    allowed_outcomes,
    check_files,
    draw_campaign,
    jerk_allowance,
)
from bt_insert.factory import build_cell
from bt_insert.motion.control_loop import ControlLoop
from bt_insert.runner import EpisodeResult, run_episode
from bt_insert.sim.faults import FaultInjector, SafetyMonitor
from bt_insert.sim.lockstep_bus import LockstepBus


def faulty(kind: str, **settings: Any) -> dict[str, Any]:
    """A ``three_holes_config`` override setting one fault kind."""
    return {f"sim__faults__{kind}": {"rate": 1.0, **settings}}


def episode(tmp_path: Path, **overrides: Any) -> tuple[EpisodeResult, dict[str, Any]]:
    config = three_holes_config(**overrides)
    result = run_episode(config, tmp_path, build_cell)
    assert check_files(tmp_path, int(result.outcome)) == []
    assert result.ground_truth is not None
    return result, result.ground_truth


def test_fault_settings_are_validated_with_their_key_path() -> None:
    with pytest.raises(ConfigError, match=r"sim\.faults\.can_drop\.rate"):
        config_from_dict({"sim": {"faults": {"can_drop": {"rate": 1.5}}}})
    with pytest.raises(ConfigError, match=r"sim\.faults\.can_dorp"):
        config_from_dict({"sim": {"faults": {"can_dorp": {"rate": 0.5}}}})
    with pytest.raises(ConfigError, match=r"sim\.faults\.melfa_lost\.onset_s"):
        config_from_dict({"sim": {"faults": {"melfa_lost": {"onset_s": float("nan")}}}})
    with pytest.raises(ConfigError, match="can_bus_error needs ft_bus: lockstep"):
        config_from_dict({"sim": {"ft_bus": "virtual", "faults": {"can_bus_error": {"rate": 1}}}})
    faults = config_from_dict({"sim": {"faults": {"melfa_late": {"rate": 0.1}}}}).sim.faults
    assert faults.active == ["melfa_late"] and faults.melfa
    assert set(FaultsConfig.model_fields) >= set(FAULT_KINDS)


def test_the_injector_keeps_to_onset_count_and_rate_and_is_seeded() -> None:
    faults = FaultsConfig.model_validate(
        {
            "can_drop": {"rate": 0.25, "onset_s": 1.0},
            "melfa_lost": {"rate": 1.0, "count": 3},
            "ft_stale": {"rate": 1.0, "count": 1, "duration_s": 0.5},
        }
    )

    def draws(seed: int) -> list[bool]:
        clock = VirtualClock()
        injector = FaultInjector(faults, seed, clock)
        out = []
        for _ in range(2000):
            clock.advance(0.001)
            out.append(injector.strikes("can_drop"))
        assert not any(out[:999]) and injector.first_hit_s["can_drop"] >= 1.0
        assert injector.strikes("wrench_nan") is False  # not configured
        assert [injector.strikes("melfa_lost") for _ in range(5)] == [True] * 3 + [False] * 2
        holding = []
        for _ in range(1000):
            clock.advance(0.001)
            holding.append(injector.holding("ft_stale"))
        assert sum(holding) in (500, 501) and all(holding[:500]) and not any(holding[502:])
        return out

    first = draws(7)
    assert first == draws(7) and first != draws(8)
    assert 0.2 < sum(first[1000:]) / 1000 < 0.3


def test_a_bus_error_fails_every_end_of_the_channel_until_it_recovers() -> None:
    a, b = LockstepBus("bus-error-test"), LockstepBus("bus-error-test")
    try:
        a.send(can.Message(arbitration_id=1, data=b"x", is_extended_id=False))
        a.set_bus_error("bus-off")
        for end in (a, b):
            with pytest.raises(can.CanOperationError, match="bus-off"):
                end.recv(timeout=0)
        a.set_bus_error(None)
        assert b.recv(timeout=0) is None  # the frame queued before the bus-off is lost
    finally:
        a.shutdown()
        b.shutdown()


def test_damaged_frames_reach_the_real_driver_and_are_counted() -> None:
    config = three_holes_config(
        # From 10 ms on: the start-up handshake itself is not hit.
        sim__faults__can_corrupt={"rate": 0.2, "onset_s": 0.01},
        sim__faults__can_drop={"rate": 0.1, "onset_s": 0.01},
    )
    cell = build_cell(config)
    try:
        assert cell.advance is not None
        cell.advance(0.35)
        counters = cell.ft_sensor.counters  # type: ignore[attr-defined]
        assert counters.malformed + counters.unknown_ids + counters.order_breaks > 0
        assert 0 < counters.samples < round(0.35 * config.sim.ft_rate_hz)
        assert not cell.ft_sensor.is_stale()
    finally:
        cell.close()


def test_a_nan_sample_between_two_cycles_is_caught_by_the_loop() -> None:
    # Regression: the loop read only the newest sample, so at a sensor rate above the
    # cycle rate a NaN (or saturated) sample decoded before it went unseen.
    config = three_holes_config(sim__ft_rate_hz=1000, **faulty("wrench_nan", count=1, onset_s=0.1))
    cell = build_cell(config)
    loop = ControlLoop(cell, config)
    try:
        loop.start()
        poisoned: list[Wrench] = []
        while not poisoned:
            loop.step(1)
            poisoned = [w for w in cell.ft_sensor.samples_since(0) if np.isnan(w.force).all()]
        latest = cell.ft_sensor.latest()
        assert latest is not None and np.isfinite(latest.force).all()
        assert loop.safety_fault is None
        loop.step(1)
        fault = loop.safety_fault
        assert fault is not None and "not finite" in fault.reason
        assert f"sample {poisoned[0].sequence} " in fault.reason
    finally:
        loop.close()
        cell.close()


@pytest.mark.episode
@pytest.mark.parametrize(
    ("kind", "settings", "reason"),
    [
        ("can_bus_error", {"onset_s": 1.0, "duration_s": 0.2}, "bus-off"),
        ("ft_stale", {"onset_s": 1.0, "duration_s": 0.5}, "stale"),
        ("ft_frozen", {"onset_s": 1.0, "count": 1, "duration_s": 1.0}, "frozen"),
        ("wrench_nan", {"onset_s": 1.0, "count": 1}, "not finite"),
        ("wrench_saturation", {"onset_s": 1.0, "count": 1}, "overload"),
        ("wrench_spike", {"onset_s": 1.0, "count": 1}, "above safety.max_force_n"),
    ],
)
def test_sensor_faults_abort_and_brake_along_the_ramp(
    tmp_path: Path, kind: str, settings: dict[str, Any], reason: str
) -> None:
    result, truth = episode(tmp_path, **faulty(kind, **settings))
    assert result.outcome == Outcome.SAFETY_ABORT, result.reason
    assert reason in result.reason
    monitor = truth["monitor"]
    assert monitor["at_rest"] and monitor["stop_ramp_cycles"] > 10
    assert monitor["stop_ramp_peak_jerk_mm_s3"] <= monitor["jerk_limit_mm_s3"] * 1.001
    assert truth["faults"]["hits"][kind] >= 1


@pytest.mark.episode
def test_an_empty_depth_image_is_a_camera_fault_not_a_failed_insertion(tmp_path: Path) -> None:
    # Regression: the frame check's InputError ended the episode as not inserted (exit 1).
    result, _ = episode(tmp_path, **faulty("camera_empty_depth", count=1))
    assert result.outcome == Outcome.SAFETY_ABORT
    assert "camera delivered an unusable frame" in result.reason


@pytest.mark.episode
@pytest.mark.parametrize(
    ("kind", "outcome", "text"),
    [
        ("camera_missing", Outcome.SAFETY_ABORT, "no frame arrived"),
        ("scorer_timeout", Outcome.SAFETY_ABORT, "timed out"),
        ("scorer_error", Outcome.NOT_INSERTED, "InjectedFault"),
        ("worker_exception", Outcome.NOT_INSERTED, "InjectedFault"),
    ],
)
def test_camera_scorer_and_job_faults_end_as_documented(
    tmp_path: Path, kind: str, outcome: Outcome, text: str
) -> None:
    result, _ = episode(tmp_path, **faulty(kind))
    assert result.outcome == outcome, result.reason
    assert text in result.reason
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["exit_code"] == int(outcome) and summary["ground_truth"]["inserted_hole"] is None


@pytest.mark.episode
def test_a_lost_melfa_link_is_a_device_fault(tmp_path: Path) -> None:
    # 7.1 ms Q-type cycle: half the UDP exchanges.
    result, truth = episode(
        tmp_path, cell__cycle_time_s=0.0071, **faulty("melfa_lost", onset_s=2.0)
    )
    assert result.outcome == Outcome.SAFETY_ABORT
    assert "MELFA" in result.reason and "no valid reply" in result.reason
    assert truth["faults"]["hits"]["melfa_lost"] >= 2


@pytest.mark.episode
def test_occasional_melfa_reply_faults_are_ridden_out(tmp_path: Path) -> None:
    result, truth = episode(
        tmp_path,
        cell__cycle_time_s=0.0071,
        sim__faults__melfa_wrong_counter={"rate": 0.02},
        sim__faults__melfa_short={"rate": 0.02},
    )
    hits = truth["faults"]["hits"]
    assert hits["melfa_wrong_counter"] > 0 and hits["melfa_short"] > 0
    assert result.outcome == Outcome.INSERTED, result.reason
    assert truth["inserted_hole"] == truth["peg_hole"]


def test_the_monitor_finds_the_stop_ramp_and_its_jerk() -> None:
    dt, jerk = 0.004, 1000.0
    monitor = SafetyMonitor(dt, max_force_n=10.0, max_jerk_mm_s3=jerk)
    # Constant speed, then a ramp at constant jerk -j, then +j, to rest.
    positions, velocity, acceleration, z = [], 10.0, 0.0, 0.0
    for _ in range(50):
        z += velocity * dt
        positions.append(z)
    steps = round(float(np.sqrt(velocity / jerk)) / dt)
    for j in [-jerk] * steps + [jerk] * steps:
        acceleration += j * dt
        velocity += acceleration * dt
        z += velocity * dt
        positions.append(z)
    positions += [z] * 5
    for i, p in enumerate(positions):
        monitor.observe(np.array([0.0, 0.0, 12.0 if 10 <= i < 13 else 0.0]), np.array([0, 0, p]))
    summary = monitor.summary()
    assert summary["longest_force_excursion_cycles"] == 3 and summary["peak_force_n"] == 12.0
    assert summary["stop_ramp_cycles"] >= 2 * steps
    assert summary["stop_ramp_peak_jerk_mm_s3"] == pytest.approx(jerk, rel=0.05)
    assert summary["at_rest"]


def test_allowed_outcomes_follow_the_documented_codes() -> None:
    config = three_holes_config()
    assert allowed_outcomes(["can_drop"], 0, True, False, config) == [0]
    assert allowed_outcomes(["can_drop"], 0, False, True, config) == [1, 3]
    assert allowed_outcomes(["can_drop"], 4, True, False, config) == [0, 3]
    assert allowed_outcomes(["wrench_nan"], 1, True, False, config) == [3]
    assert allowed_outcomes(["scorer_error"], 1, False, False, config) == [1]
    assert jerk_allowance(config) == 0.0
    assert allowed_outcomes(["wrench_spike"], 1, True, False, config) == [3]
    small = three_holes_config(sim__faults__spike_n=25.0, sim__faults__wrench_spike={"rate": 0.1})
    assert allowed_outcomes(["wrench_spike"], 1, True, False, small) == [0, 3]
    # A frozen stream must be caught once it lasts twice the detection time (50 samples).
    for duration_s, allowed in ((0.1, [0, 3]), (0.4, [3])):
        frozen = three_holes_config(sim__faults__ft_frozen={"rate": 0.5, "duration_s": duration_s})
        assert allowed_outcomes(["ft_frozen"], 1, True, False, frozen) == allowed


def test_the_campaign_draws_every_kind_in_turn_and_is_seeded() -> None:
    specs = draw_campaign(2 * len(FAULT_KINDS), 3, ["a", "b"])
    assert sorted(s.kind for s in specs[: len(FAULT_KINDS)]) == sorted(FAULT_KINDS)
    assert specs == draw_campaign(2 * len(FAULT_KINDS), 3, ["a", "b"])
    assert all(0.01 <= s.rate <= 1.0 and 0.0 <= s.onset_s <= 20.0 for s in specs)
    # Captures, queries and jobs all come early: their faults are drawn to strike then.
    early = [s for s in specs if s.kind in PERCEPTION_FAULTS]
    assert len(early) == 2 * len(PERCEPTION_FAULTS)
    assert all(0.1 <= s.rate <= 1.0 and s.onset_s <= 6.0 for s in early)
    with pytest.raises(Exception, match="--max-perception-onset"):
        draw_campaign(3, 0, ["a"], max_perception_onset_s=float("nan"))
    with pytest.raises(Exception, match="--kind"):
        draw_campaign(3, 0, ["a"], ["can_drop", "nope"])


@pytest.mark.episode
def test_a_small_campaign_finds_no_uncaught_error_false_success_or_missing_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from bt_insert.cli import main

    # The ideal cell keeps the episodes short; the faults are what is under test.
    base = tmp_path / "ideal.yaml"
    base.write_text("sim:\n  preset: ideal\n")
    out = tmp_path / "campaign"
    code = main(
        [
            "eval",
            "faults",
            "--config",
            str(base),
            "--episodes",
            "6",
            "--seed",
            "4",
            "--scene",
            THREE_HOLES,
            "--max-onset",
            "8",
            # One kind per family; the full mix is the benchmark's (eval faults --episodes
            # 1000), whose MELFA episodes cost wall time per exchange.
            *("--kind", "can_corrupt", "--kind", "can_bus_error", "--kind", "wrench_nan"),
            *("--kind", "camera_empty_depth", "--kind", "scorer_timeout"),
            *("--kind", "melfa_dropped_pose"),
            "--out",
            str(out),
        ]
    )
    table = capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    totals = results["totals"]
    assert results["complete"] and totals["episodes"] == 6, table
    assert totals["struck"] >= 3, table
    for column in ("uncaught", "false_success", "missing_files", "inconsistent_exit"):
        assert totals[column] == 0, table
    assert results["safety_aborts_braked"] == results["safety_aborts"], table
    assert code == 0
    assert (out / "summary.txt").read_text().startswith("fault kind")
    assert len(list((out / "episodes").iterdir())) == 6
