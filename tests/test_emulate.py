"""A real cell's own file run against emulated devices (``run --cell CELL.yaml
--emulate``), the reduced-speed first run (``--speed``) and the CAN bit rate's origin."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import can
import pytest

from bt_insert.cli import main
from bt_insert.config import Config, FTSensorConfig, load_config, with_speed_fraction
from bt_insert.drivers.rft import configured_bitrate
from bt_insert.errors import ConfigError

EXAMPLE = resources.files("bt_insert") / "data" / "cell_melfa_rv4frl.yaml"


@pytest.mark.episode
def test_the_shipped_cell_inserts_on_emulated_devices(tmp_path: Path) -> None:
    out = tmp_path / "emulated"
    with resources.as_file(EXAMPLE) as cell:
        argv = ["run", "--cell", str(cell), "--emulate", "--scene", "nuc-backpanel"]
        # Seed 2 seats the plug at the first attempt, as seeds 3 and 6 do (seeds 0 and 1
        # miss the HDMI with the paper's 5 mm spiral at the arm's errors they draw).
        code = main([*argv, "--peg", "hdmi", "--seed", "2", "--out", str(out), "--quiet"])
    summary = json.loads((out / "summary.json").read_text())
    assert code == 0, summary["reason"]
    assert summary["ground_truth"]["inserted_hole"] == "hdmi"
    assert summary["tares"][0]["where"] == "Tare At Start"


def test_emulate_needs_a_real_cell_file(tmp_path: Path) -> None:
    argv = ["run", "--cell", "sim", "--emulate", "--out", str(tmp_path / "x"), "--quiet"]
    assert main(argv) == 2


def test_speed_scales_every_speed_and_acceleration_limit() -> None:
    with resources.as_file(EXAMPLE) as cell:
        config = load_config(cell)
    slow = with_speed_fraction(config, 0.25)
    assert slow.motion.max_velocity_mm_s == pytest.approx(0.25 * config.motion.max_velocity_mm_s)
    assert slow.motion.max_acceleration_mm_s2 == pytest.approx(
        0.25 * config.motion.max_acceleration_mm_s2
    )
    assert slow.motion.max_angular_velocity_rad_s == pytest.approx(
        0.25 * config.motion.max_angular_velocity_rad_s
    )
    spiral = config.insertion.spiral.tangential_speed_mm_s
    assert slow.insertion.spiral.tangential_speed_mm_s == pytest.approx(0.25 * spiral)
    assert slow.insertion.approach_speed_mm_s == pytest.approx(
        0.25 * config.insertion.approach_speed_mm_s
    )
    # Forces, jerks and the rest are not speeds.
    assert slow.motion.max_jerk_mm_s3 == config.motion.max_jerk_mm_s3
    assert slow.insertion.contact_force_n == config.insertion.contact_force_n
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ConfigError, match="--speed"):
            with_speed_fraction(Config(), bad)


def test_speed_on_the_command_line_is_checked(tmp_path: Path) -> None:
    argv = ["run", "--speed", "2", "--out", str(tmp_path / "x"), "--quiet"]
    assert main(argv) == 2


def test_the_bitrate_falls_back_to_python_can_configuration(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_BITRATE", "500000")
    settings = can.util.load_config()
    assert configured_bitrate(FTSensorConfig(), settings) == 500_000
    assert configured_bitrate(FTSensorConfig(bitrate=250_000), settings) == 250_000
    monkeypatch.delenv("CAN_BITRATE")
    assert configured_bitrate(FTSensorConfig(), can.util.load_config()) == 1_000_000
