"""Configuration: paper defaults, YAML loading, errors naming the key path."""

from __future__ import annotations

from pathlib import Path

import pytest

from bt_insert.config import Config, dump_config, load_config, with_overrides
from bt_insert.errors import ConfigError


def test_defaults_are_the_papers_values() -> None:
    config = Config()
    assert config.detection.z_threshold_mm == 50.0
    assert config.detection.overview_height_mm == 500.0
    assert config.insertion.approach_height_mm == 3.0
    assert config.insertion.contact_force_n == 1.0
    assert config.insertion.spiral.max_radius_mm == 5.0
    assert config.insertion.spiral.turns == 10.0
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
