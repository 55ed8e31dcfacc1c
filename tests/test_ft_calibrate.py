"""``bt-insert cell ft-calibrate``: the payload and offsets of the simulated sensor
recovered by turning the wrist, written into the file with its comments kept."""

from __future__ import annotations

import shutil
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from bt_insert.cli import main
from bt_insert.config import load_config
from bt_insert.emulation import emulated
from bt_insert.sim.errors import draw_cell_errors

SIM_CELL = """\
# A simulated cell with the realistic sensor errors.
cell:
  kind: sim
  ft:
    model: RFT64-6A01   # the sensor on the wrist
sim:
  seed: 7
  preset: realistic
"""


@pytest.mark.episode
def test_ft_calibrate_recovers_the_simulated_payload(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cell = tmp_path / "cell.yaml"
    cell.write_text(SIM_CELL)
    config = load_config(cell)
    truth = draw_cell_errors(config.sim, config.cell.cycle_time_s).ft
    assert main(["cell", "ft-calibrate", str(cell), "--window-s", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "station 6:" in out and "written to" in out
    fitted = load_config(cell).cell.ft
    assert fitted.payload.mass_kg == pytest.approx(truth.payload.mass_kg, abs=0.01)
    np.testing.assert_allclose(fitted.payload.cog_mm, truth.payload.cog_mm, atol=1.5)
    # The offsets drift while the wrist turns (sim.errors.ft_drift_*): a few seconds' worth.
    elapsed_min = 0.5
    drift = np.abs(truth.drift_per_s[:3]) * 60.0 * elapsed_min
    assert np.all(
        np.abs(np.subtract(fitted.offset.force_n, truth.payload.force_offset_n)) < 0.05 + drift
    )
    text = cell.read_text()
    assert text.startswith(SIM_CELL.splitlines()[0]) and "# the sensor on the wrist" in text
    assert (tmp_path / "cell.yaml.bak").read_text() == SIM_CELL


def test_dry_run_leaves_the_file(tmp_path: Path) -> None:
    cell = tmp_path / "cell.yaml"
    cell.write_text(SIM_CELL)
    argv = ["cell", "ft-calibrate", str(cell), "--window-s", "0.2", "--tilt-deg", "20"]
    assert main([*argv, "--dry-run"]) == 0
    assert cell.read_text() == SIM_CELL and not (tmp_path / "cell.yaml.bak").exists()


def test_a_tilt_too_small_to_identify_is_bad_input(tmp_path: Path) -> None:
    cell = tmp_path / "cell.yaml"
    cell.write_text(SIM_CELL)
    argv = ["cell", "ft-calibrate", str(cell), "--window-s", "0.1", "--tilt-deg", "1"]
    assert main(argv) == 2
    assert cell.read_text() == SIM_CELL


def test_emulating_a_simulated_cell_is_refused(tmp_path: Path) -> None:
    cell = tmp_path / "cell.yaml"
    cell.write_text(SIM_CELL)
    assert main(["cell", "ft-calibrate", str(cell), "--emulate"]) == 2


def test_the_shipped_cell_emulates_with_its_own_settings() -> None:
    example = resources.files("bt_insert") / "data" / "cell_melfa_rv4frl.yaml"
    with resources.as_file(example) as path:
        real = load_config(path)
    config = emulated(real)
    assert config.cell.kind == "sim" and config.sim.robot_link == "melfa"
    assert config.cell.robot == real.cell.robot and config.motion == real.motion
    assert config.sim.ft_rate_hz == real.cell.ft.rate_hz
    assert config.views.peg.source == "camera"


def test_shipped_file_copies_keep_their_comments(tmp_path: Path) -> None:
    example = resources.files("bt_insert") / "data" / "cell_melfa_rv4frl.yaml"
    cell = tmp_path / "cell.yaml"
    with resources.as_file(example) as source:
        shutil.copyfile(source, cell)
    from bt_insert.yaml_edit import update_config_file

    update_config_file(cell, {("cell", "ft", "offset", "force_n"): [0.1, -0.2, 0.3]})
    before = (tmp_path / "cell.yaml.bak").read_text().splitlines()
    after = cell.read_text().splitlines()
    added = [line for line in after if line not in before]
    assert added == ["    offset:", "      force_n: [0.1, -0.2, 0.3]"]
    assert [line for line in before if line not in after] == []
