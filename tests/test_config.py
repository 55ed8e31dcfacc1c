"""Configuration: paper defaults, YAML loading, errors naming the key path."""

from __future__ import annotations

from pathlib import Path

import pytest

from bt_insert.config import Config, config_from_dict, dump_config, load_config, with_overrides
from bt_insert.errors import ConfigError


def test_defaults_are_the_papers_values() -> None:
    config = Config()
    assert config.detection.z_threshold_mm == 50.0
    assert config.detection.overview_height_mm == 500.0
    assert config.insertion.approach_height_mm == 3.0
    assert config.insertion.contact_force_n == 1.0
    # The spiral is wider and denser than the paper's 5 mm and 10 turns: it must cover the
    # realistic preset's p95 localisation error at a pitch the tightest lead-ins catch.
    spiral = config.insertion.spiral
    assert spiral.max_radius_mm == 6.0 and spiral.turns == 21.0
    assert spiral.max_radius_mm / spiral.turns < 0.3
    assert (config.insertion.n_id, config.insertion.n_se2) == (2, 2)
    assert config.views.angled_view_deg == 30.0
    assert config.cycles_per_tick == 10


def test_yaml_round_trip(tmp_path: Path) -> None:
    config = with_overrides(Config(), {"sim.seed": 7, "insertion.n_id": 3})
    path = tmp_path / "c.yaml"
    path.write_text(dump_config(config))
    assert load_config(path) == config


def test_bad_value_names_file_and_key_path(tmp_path: Path) -> None:
    path = tmp_path / "cell.yaml"
    path.write_text("insertion:\n  spiral:\n    max_radius_mm: -1\n")
    with pytest.raises(
        ConfigError, match=r"cell\.yaml: insertion\.spiral\.max_radius_mm: .*greater than 0"
    ):
        load_config(path)


def test_unknown_key_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("motion:\n  max_speed: 3\n")
    with pytest.raises(ConfigError, match=r"motion\.max_speed: Extra inputs are not permitted"):
        load_config(path)


def test_not_yaml_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("a: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(path)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")


def test_override_unknown_key() -> None:
    with pytest.raises(ConfigError, match=r"sim\.sead: no such key"):
        with_overrides(Config(), {"sim.sead": 1})


def test_non_rigid_hand_eye_rejected() -> None:
    with pytest.raises(ConfigError, match=r"cell\.T_tool_camera"):
        with_overrides(
            Config(),
            {"cell.T_tool_camera": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]},
        )


def test_paths_in_a_file_are_relative_to_its_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import shutil

    from bt_insert.cli import main

    cell_dir = tmp_path / "cell"
    (cell_dir / "peg_views").mkdir(parents=True)
    shipped = Path(__file__).resolve().parents[1] / "bt_insert/data/cell_melfa_rv4frl.yaml"
    shutil.copy(shipped, cell_dir / "CELL.yaml")
    for name in ("cross_section.png", "angled.png"):
        shutil.copy(shipped.parent / "peg_views" / name, cell_dir / "peg_views" / name)
    (cell_dir / "scene.yaml").write_text("name: x\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    config = load_config(Path("../cell/CELL.yaml"))
    assert config.views.peg.cross_section == cell_dir.resolve() / "peg_views/cross_section.png"
    assert config.views.peg.angled == cell_dir.resolve() / "peg_views/angled.png"
    scene = load_config_text(tmp_path, "sim:\n  scene: scene.yaml\ncell:\n  ft:\n    log: ft.blf\n")
    assert scene.sim.scene == str(tmp_path.resolve() / "scene.yaml")
    assert scene.cell.ft.log == tmp_path.resolve() / "ft.blf"
    assert load_config_text(tmp_path, "sim:\n  scene: printed\n").sim.scene == "printed"
    # The shipped example, copied with its peg views, passes the offline check from anywhere.
    assert main(["cell", "check", "../cell/CELL.yaml"]) == 0


def load_config_text(folder: Path, text: str) -> Config:
    path = folder / "c.yaml"
    path.write_text(text)
    return load_config(path)


def test_a_noise_free_simulated_sensor_needs_the_frozen_check_off() -> None:
    with pytest.raises(ConfigError, match=r"sim\.force_noise_n = 0 .* safety\.frozen_samples"):
        config_from_dict({"sim": {"force_noise_n": 0}})
    quiet = config_from_dict({"sim": {"force_noise_n": 0}, "safety": {"frozen_samples": 0}})
    assert quiet.safety.frozen_samples == 0


def test_limits_too_slow_to_cross_the_workspace_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from bt_insert.cli import main

    with pytest.raises(ConfigError, match=r"motion: .*max_velocity_mm_s 0\.1 takes 18762 s"):
        config_from_dict({"motion": {"max_velocity_mm_s": 0.1}}, "CELL.yaml")
    slow = tmp_path / "slow.yaml"
    slow.write_text("motion:\n  max_velocity_mm_s: 0.1\n")
    assert main(["run", "--config", str(slow), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "raise max_velocity_mm_s to at least 6.3 or max_primitive_s" in err
    assert not (tmp_path / "out").exists()
    # Within the bound it is accepted: the bound is the key to raise for slow work.
    relaxed = {"max_velocity_mm_s": 0.1, "max_primitive_s": 20_000}
    assert config_from_dict({"motion": relaxed}, "CELL.yaml").motion.max_velocity_mm_s == 0.1


def test_a_transit_faster_than_the_real_time_link_allows_is_refused() -> None:
    real = {"kind": "real", "robot": {"max_step_mm": 0.5}}
    with pytest.raises(
        ConfigError, match=r"motion\.transit\.max_velocity_mm_s = 200 .* cell\.robot\.max_step_mm"
    ):
        config_from_dict({"cell": real})
    assert config_from_dict({"cell": {"kind": "real"}}).motion.transit.enabled
    # The default fits the slowest controller's cycle too (Q, 7.1 ms).
    q_type = {"kind": "real", "cycle_time_s": 0.0071, "robot": {"controller": "Q"}}
    assert config_from_dict({"cell": q_type}).motion.transit.max_velocity_mm_s == 200
    off = {"cell": real, "motion": {"transit": {"enabled": False}}}
    assert not config_from_dict(off).motion.transit.enabled
