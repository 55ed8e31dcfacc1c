"""``bt-insert run --tree MODULE:FUNCTION``: a user's tree from the command line."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from py_trees.common import Status
from three_holes import THREE_HOLES

from bt_insert.behaviours.context import Context
from bt_insert.behaviours.insertion import Spiral
from bt_insert.cli import main
from bt_insert.config import Config
from bt_insert.motion.primitives import SpiralSearch
from bt_insert.status import read_log
from bt_insert.testing import blackboard_values
from examples.wide_spiral import WideSpiral, create_root

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def user_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A folder of the user's modules, the current folder; ``sys.path`` restored after."""
    monkeypatch.setattr(sys, "path", list(sys.path))
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_example_swaps_every_spiral_for_the_wide_one() -> None:
    config = Config()
    root = create_root(config)
    nodes = list(root.iterate())
    wide = [node for node in nodes if isinstance(node, WideSpiral)]
    assert not [node for node in nodes if type(node) is Spiral]
    assert [node.name for node in wide] == [
        f"Wide Spiral {hole} {yaw}"
        for hole in range(1, config.insertion.n_id + 1)
        for yaw in range(1, config.insertion.n_se2 + 1)
    ]
    assert all(node.parent is not None and node.parent.name.startswith("Attempt") for node in wide)


def test_the_wide_spiral_searches_wider_at_the_same_pitch(sim_context: Context) -> None:
    spiral = sim_context.config.insertion.spiral
    behaviour = WideSpiral(widen=1.5)
    behaviour.setup(context=sim_context)
    with blackboard_values(contact_height_mm=70.0):
        primitive = behaviour.make_primitive()
    assert isinstance(primitive, SpiralSearch)
    searched = primitive.spiral
    assert searched.max_radius_mm == pytest.approx(1.5 * spiral.max_radius_mm)
    assert searched.pitch_mm == pytest.approx(spiral.max_radius_mm / spiral.turns)


@pytest.mark.episode
def test_run_runs_the_users_tree_from_the_command_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(REPO)
    out = tmp_path / "out"
    code = main(
        [
            "run",
            "--scene",
            THREE_HOLES,
            "--peg",
            "hdmi",
            "--seed",
            "1",
            "--preset",
            "ideal",
            "--quiet",
            "--tree",
            "examples.wide_spiral:create_root",
            "--out",
            str(out),
        ]
    )
    assert code == 0, capsys.readouterr()
    final = read_log(out / "ticks.jsonl")[-1]["behaviours"]
    names = {b["name"]: b["status"] for b in final.values()}
    assert names["Wide Spiral 1 1"] == Status.SUCCESS.value
    assert not any(name.startswith("Spiral") for name in names)
    assert json.loads((out / "summary.json").read_text())["outcome"] == "inserted"


@pytest.mark.parametrize(
    ("spec", "module_text", "message"),
    [
        ("mytrees", None, "expected insertion, perception or MODULE:FUNCTION"),
        ("mytrees:", None, "expected insertion, perception or MODULE:FUNCTION"),
        (":create_root", None, "expected insertion, perception or MODULE:FUNCTION"),
        ("no_such_module:create_root", None, "cannot import 'no_such_module'"),
        ("broken_tree:create_root", "import no_such_dependency\n", "No module named"),
        ("raising_tree:create_root", "raise RuntimeError('boom')\n", "raised RuntimeError: boom"),
        ("empty_tree:create_root", "", "'empty_tree' has no attribute 'create_root'"),
        ("value_tree:create_root", "create_root = 3\n", "is a int, not a function"),
    ],
)
def test_a_bad_tree_spec_is_bad_input_naming_the_option(
    user_folder: Path,
    capsys: pytest.CaptureFixture[str],
    spec: str,
    module_text: str | None,
    message: str,
) -> None:
    if module_text is not None:
        (user_folder / f"{spec.partition(':')[0]}.py").write_text(module_text)
    out = user_folder / "out"
    assert main(["run", "--quiet", "--tree", spec, "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert f"--tree {spec!r}" in error and message in error
    # Refused before the output folder or the cell were touched.
    assert not out.exists()


@pytest.mark.parametrize(
    ("module", "body", "message"),
    [
        ("list_tree", "return [1]", "returned list, not a py_trees behaviour"),
        (
            "failing_tree",
            "raise ValueError('no such hole')",
            "building the tree raised ValueError: no such hole",
        ),
    ],
)
def test_a_factory_that_builds_no_tree_is_bad_input_with_a_summary(
    user_folder: Path, capsys: pytest.CaptureFixture[str], module: str, body: str, message: str
) -> None:
    (user_folder / f"{module}.py").write_text(f"def create_root(config):\n    {body}\n")
    out = user_folder / "out"
    assert main(["run", "--quiet", "--tree", f"{module}:create_root", "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "bad_input" and message in summary["reason"]
    assert "while building the tree" in summary["reason"]
