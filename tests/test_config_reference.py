"""The configuration reference is generated from the models and checked in up to date."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import pytest
from pydantic import BaseModel, ConfigDict, Field

from bt_insert import config_reference
from bt_insert.config import Config
from bt_insert.config_reference import main, render_reference

REFERENCE = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"


def test_the_checked_in_reference_is_what_the_generator_writes() -> None:
    # Adding or changing a configuration field changes the reference: regenerate and commit.
    assert REFERENCE.read_text(encoding="utf-8") == render_reference(), (
        "docs/configuration.md is out of date with bt_insert.config: run `make docs` in the "
        "clone's top folder (or `.venv/bin/python -m bt_insert.config_reference`) and "
        "commit docs/configuration.md"
    )


def _leaf_keys(section: BaseModel, prefix: str = "") -> list[str]:
    # From the values of a default configuration, not from the annotations the generator
    # reads, so that the two walks check each other.
    keys: list[str] = []
    for name in type(section).model_fields:
        value = getattr(section, name)
        path = f"{prefix}{name}"
        keys += _leaf_keys(value, f"{path}.") if isinstance(value, BaseModel) else [path]
    return keys


def test_every_key_of_the_configuration_has_a_row() -> None:
    text = render_reference()
    keys = _leaf_keys(Config())
    assert len(keys) > 200
    missing = [key for key in keys if f"\n| `{key}` |" not in text]
    assert not missing


def test_a_row_gives_type_default_bounds_and_description() -> None:
    text = render_reference()
    assert (
        "| `insertion.n_id` | int | `2` | [1, 32] | Holes tried, best first |" in text.splitlines()
    )
    assert "| `detection.weights` | path or `null` | `null` |  | FastSAM" in text
    assert "| `motion.workspace.min_mm` | [float, float, float] | `[-600.0, -600.0, 0.0]` |" in text
    assert '| `cell.ft.tare` | `"auto"` or `"off"` | `"auto"` |  | auto: tare' in text


class _Section(BaseModel):
    """A base whose docstring no section without one of its own may borrow."""

    model_config = ConfigDict(extra="forbid")


class _Simulated(_Section):
    """The simulated cell, see :class:`~bt_insert.config.Config` and ``sim.seed``."""

    kind: Literal["sim"] = "sim"
    seed: int = Field(0, ge=0, description="Either a | or b")


class _Real(_Section):
    kind: Literal["real"] = "real"
    ids: tuple[Annotated[int, Field(ge=0, le=7)], Annotated[int, Field(gt=0)]] = (1, 2)


class _Top(_Section):
    cell: Annotated[_Simulated | _Real, Field(discriminator="kind")] = _Simulated()
    extra: _Simulated | None = None
    names: list[str] = Field(default_factory=list, min_length=1, max_length=4)
    ratio: float = Field(0.5, lt=1)
    pairs: list[tuple[float, ...]] = Field(default_factory=list)


def test_unions_of_sections_get_a_heading_per_variant() -> None:
    lines = render_reference(_Top).splitlines()
    assert "## Top-level keys" in lines
    assert '## `cell` (kind: "sim")' in lines and '## `cell` (kind: "real")' in lines
    assert "## `extra` (optional: `null` by default)" in lines
    # A section without a docstring of its own does not borrow its base class's.
    real = lines.index('## `cell` (kind: "real")')
    assert lines[real + 2].startswith("| key |")


def test_bounds_types_and_docstrings_read_as_markdown() -> None:
    lines = render_reference(_Top).splitlines()
    assert "| `names` | list of str | `[]` | length [1, 4] |  |" in lines
    assert "| `ratio` | float | `0.5` | < 1 |  |" in lines
    assert "| `pairs` | list of list of float | `[]` |  |  |" in lines
    assert '| `cell.kind` | `"sim"` | `"sim"` |  |  |' in lines
    assert "| `cell.seed` | int | `0` | >= 0 | Either a \\| or b |" in lines
    assert "| `cell.ids` | [int, int] | `[1, 2]` | items [0, 7]; > 0 |  |" in lines
    assert "The simulated cell, see `Config` and `sim.seed`." in lines


def test_the_command_writes_the_reference(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "configuration.md"
    assert main(["--out", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == render_reference()
    assert capsys.readouterr().out.strip() == str(out)


def test_an_unwritable_out_is_bad_input_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["--out", str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert error.startswith(f"{tmp_path}: cannot write the configuration reference")


def test_make_docs_regenerates_the_checked_in_file() -> None:
    root = REFERENCE.parents[1]
    assert root / config_reference.DEFAULT_OUT == REFERENCE
    assert config_reference.REGENERATE == "make docs"
    makefile = (root / "Makefile").read_text(encoding="utf-8")
    recipe = makefile.split("\ndocs:", 1)[1].split("\n\n", 1)[0]
    assert f"-m bt_insert.config_reference --out {config_reference.DEFAULT_OUT}" in recipe
