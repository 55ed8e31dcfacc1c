"""Bad and hostile input on every verb: a clear message naming the file and the key path,
exit 2, no traceback, no hang.

Every case goes through the command line's ``main`` as a user would; an uncaught
exception would surface as exit 4 ("internal error") and fail the test.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from three_holes import THREE_HOLES

from bt_insert.cli import main
from bt_insert.config import Config, load_config
from bt_insert.errors import ConfigError, InputError
from bt_insert.eval.dataset import write_category
from bt_insert.inputs import MAX_CONFIG_BYTES, MAX_SCENE_BYTES
from bt_insert.sim.scene_file import MAX_POLYGON_VERTICES, clear_scene_cache, load_scene
from bt_insert.views import View, ViewPair

NOT_UTF8 = b"insertion:\n  n_id: 2\n# \xff\xfe caf\xe9\n"


def exit_code(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    code = main(list(argv))
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return code, captured.err + captured.out


def write(path: Path, text: str | bytes) -> Path:
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def scene_text(**changes: object) -> str:
    data = yaml.safe_load(Path(THREE_HOLES).read_text())
    for dotted, value in changes.items():
        node = data
        *parents, last = dotted.split("__")
        for part in parents:
            node = node[int(part)] if isinstance(node, list) else node[part]
        node[last] = value
    return yaml.safe_dump(data)


def small_dataset(root: Path) -> Path:
    image = np.full((24, 24, 3), 90, np.uint8)
    pair = ViewPair(View(image, "cross"), View(image, "angled"))
    write_category(root, "toys", {"a": pair}, {"ha": pair}, {"a": "ha"})
    return root


# -- non-UTF-8 files on every verb ------------------------------------------------------


def test_non_utf8_files_are_bad_input_on_every_verb(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    binary = write(tmp_path / "binary.yaml", NOT_UTF8)
    log = write(tmp_path / "ticks.jsonl", NOT_UTF8)
    dataset = small_dataset(tmp_path / "dataset")
    write(dataset / "toys" / "labels.yaml", NOT_UTF8)
    out = str(tmp_path / "out")
    for argv in (
        ["run", "--config", str(binary), "--out", out],
        ["run", "--scene", str(binary), "--out", out],
        ["run", "--cell", str(binary), "--out", out],
        ["render", str(log), "--out", out],
        ["view", str(log), "--out", f"{out}/view.html"],
        ["scene", "render", str(binary), "--out", out],
        ["eval", "matching", str(dataset), "--out", out],
        ["eval", "matching", str(dataset.parent), "--config", str(binary), "--out", out],
        ["eval", "e2e", "--config", str(binary), "--out", out],
        ["eval", "e2e", "--scene", str(binary), "--out", out],
        ["cell", "check", str(binary)],
        ["cell", "melfa-program", str(binary)],
        ["cell", "calibrate", "--poses", str(binary), "--targets", str(binary), "--config", out],
    ):
        code, text = exit_code(capsys, *argv)
        assert code == 2, (argv, text)
        assert "not UTF-8" in text, (argv, text)
        assert any(name in text for name in ("binary.yaml", "labels.yaml", "ticks.jsonl"))


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log", ".csv"])
def test_a_garbage_can_log_is_bad_input(
    suffix: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = write(tmp_path / f"ft{suffix}", NOT_UTF8 + bytes(range(256)))
    code, text = exit_code(capsys, "ft", "replay", str(log))
    assert code == 2 and f"ft{suffix}: cannot read" in text


# -- options --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "--seed", "-1"],
        ["scene", "render", "printed", "--seed", "-1"],
        ["eval", "e2e", "--seed", "-1", "--placements", "1"],
    ],
)
def test_a_negative_seed_is_bad_input(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, text = exit_code(capsys, *argv, "--out", str(tmp_path / "out"))
    assert code == 2 and "seed" in text


def _out_cases(tmp_path: Path) -> list[Path]:
    afile = write(tmp_path / "a-file", "x")
    return [afile, afile / "under-a-file"]


@pytest.mark.parametrize(
    "verb",
    [
        ["run"],
        ["render", "LOG"],
        ["scene", "render", "printed"],
        ["eval", "e2e", "--placements", "1", "--peg", "hdmi"],
        ["eval", "matching", "DATASET"],
    ],
)
def test_an_out_folder_that_is_a_file_or_under_one_is_bad_input(
    verb: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "ticks.jsonl"
    node = {"id": "1", "status": "SUCCESS", "name": "Root", "children": [], "data": {}}
    log.write_text(json.dumps({"behaviours": {"1": node}, "root": "1", "tick": 3}) + "\n")
    dataset = small_dataset(tmp_path / "dataset")
    argv = [str(log) if a == "LOG" else str(dataset) if a == "DATASET" else a for a in verb]
    for out in _out_cases(tmp_path):
        code, text = exit_code(capsys, *argv, "--out", str(out))
        assert code == 2, (argv, text)
        assert str(tmp_path / "a-file") in text


def test_a_read_only_out_folder_is_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    # /sys refuses new files even to root, unlike a folder with its write bits cleared.
    readonly = Path("/sys")
    try:
        (readonly / "bt-insert-probe").touch()
    except OSError:
        pass
    else:
        pytest.skip("/sys is writable here")
    code, text = exit_code(capsys, "run", "--out", str(readonly))
    assert code == 2 and "/sys" in text and "not writable" in text


# -- the tick log ---------------------------------------------------------------------------


def _node(node_id: str, **fields: object) -> dict[str, object]:
    base: dict[str, object] = {
        "id": node_id,
        "status": "SUCCESS",
        "name": f"Node {node_id}",
        "children": [],
        "data": {},
    }
    base.update(fields)
    return base


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ({"behaviours": {"a": _node("a")}, "root": "a"}, "no 'tick'"),
        ({"behaviours": {"a": _node("a")}, "tick": 1}, "no 'root'"),
        ({"behaviours": {"a": {"id": "a", "status": "SUCCESS"}}, "root": "a", "tick": 1}, "name"),
        ({"behaviours": {"a": _node("a", status="WEIRD")}, "root": "a", "tick": 1}, "WEIRD"),
        (
            {"behaviours": {"a": _node("a", children=["b"]), "b": _node("b", children=["a"])}}
            | {"root": "a", "tick": 1},
            "cyclic",
        ),
        ({"behaviours": {"a": _node("a", children=["a"])}, "root": "a", "tick": 1}, "cyclic"),
        ({"behaviours": {"a": _node("a", children=["zz"])}, "root": "a", "tick": 1}, "'zz'"),
        ({"behaviours": {"a": _node("a")}, "root": "a", "tick": "../../x"}, "tick"),
        ({"behaviours": {"a": _node("a")}, "root": "a", "tick": "1/2"}, "tick"),
        ({"behaviours": {"a": _node("a")}, "root": "a", "tick": -3}, "tick"),
        ({"behaviours": {"a": _node("a")}, "root": "a", "tick": True}, "tick"),
        (
            {"behaviours": {"a": _node("a")}, "root": "a", "tick": 1, "timestamp": math.nan},
            "not JSON: NaN is not a JSON value",
        ),
        (
            {"behaviours": {"a": _node("a", colour='red"]; x [label="pwned')}}
            | {"root": "a", "tick": 1},
            "colour",
        ),
        ({"behaviours": {"a": _node("a")}, "root": "a", "tick": 1, "time_s": "nan"}, "time_s"),
        (
            {
                "behaviours": {str(k): _node(str(k), children=[str(k + 1)]) for k in range(300)}
                | {"300": _node("300")},
                "root": "0",
                "tick": 1,
            },
            "deeper",
        ),
    ],
)
def test_malformed_tick_log_lines_are_bad_input(
    line: dict[str, object], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = write(tmp_path / "ticks.jsonl", json.dumps(line) + "\n")
    code, text = exit_code(capsys, "render", str(log), "--out", str(tmp_path / "out"))
    assert code == 2, text
    assert "ticks.jsonl:1" in text and message in text
    assert not list(tmp_path.parent.glob("x*"))


def test_feedback_and_names_cannot_break_out_of_their_dot_strings(tmp_path: Path) -> None:
    hostile = 'a\\"]; evil [label="x'
    node = _node("a", name=hostile, data={"Feedback": "ends with a backslash \\"})
    log = write(
        tmp_path / "ticks.jsonl", json.dumps({"behaviours": {"a": node}, "root": "a", "tick": 1})
    )
    assert main(["render", str(log), "--out", str(tmp_path / "out")]) == 0
    dot = (tmp_path / "out" / "tick_1.dot").read_text()
    assert "evil [" not in dot.replace('\\"]; evil [', "")
    assert "evil" in (tmp_path / "out" / "tick_1.svg").read_text()  # drawn as text


def test_a_behaviour_without_data_is_drawn_with_the_defaults(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # ``data`` (type, feedback) is optional in a snapshot; a later delta may still set it.
    bare = {"id": "a", "status": "RUNNING", "name": "Bare", "children": []}
    delta = {"delta": True, "tick": 2, "timestamp": 2.0, "time_s": 0.1}
    delta["behaviours"] = {"a": {"data": {"Feedback": "later"}}}
    board = {"behaviours": {}, "data": {}}
    keyframe = {
        "behaviours": {"a": bare},
        "root": "a",
        "tick": 1,
        "visited_path": [],
        "blackboard": board,
    }
    lines = [keyframe, delta]
    log = write(tmp_path / "ticks.jsonl", "".join(json.dumps(line) + "\n" for line in lines))
    for tick in ("1", "2"):
        code, text = exit_code(capsys, "render", str(log), "--tick", tick, "--out", str(tmp_path))
        assert code == 0, text
    assert "--> Bare [*]" in (tmp_path / "tick_1.txt").read_text()
    assert "--> Bare [*] -- later" in (tmp_path / "tick_2.txt").read_text()


def test_a_scene_file_as_a_dataset_category_is_named_by_its_stem(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "plates").mkdir()
    scene = write(tmp_path / "plates" / "three-holes.yaml", Path(THREE_HOLES).read_text())
    out = tmp_path / "dataset"
    argv = ["scene", "dataset", "--out", str(out), "--size", "48", "--category", str(scene)]
    code, text = exit_code(capsys, *argv)
    assert code == 0, text
    assert (out / "three-holes" / "labels.yaml").is_file()
    assert sorted(p.name for p in scene.parent.iterdir()) == ["three-holes.yaml"]
    twin = write(tmp_path / "three-holes.yaml", Path(THREE_HOLES).read_text())
    code, text = exit_code(capsys, *argv, "--category", str(twin))
    assert code == 2 and "would both be category 'three-holes'" in text


def test_a_real_cell_given_as_config_is_not_silently_simulated(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from bt_insert.cli import build_parser
    from bt_insert.cli.run import load_run_config

    example = Path(__file__).resolve().parents[1] / "bt_insert/data/cell_melfa_rv4frl.yaml"
    out = tmp_path / "out"
    code, text = exit_code(capsys, "run", "--config", str(example), "--out", str(out))
    assert code == 2 and "describes a real cell (cell.kind: real)" in text
    assert f"--cell {example}" in text and not out.exists()
    # Asked for by name, the simulator runs with the cell's settings.
    args = build_parser().parse_args(["run", "--cell", "sim", "--config", str(example)])
    config = load_run_config(args)
    assert config.cell.kind == "sim" and config.insertion.seat.depth_mm == 8.0


# -- configuration values ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("tree:\n  tick_period_s: .inf\n", "tree.tick_period_s"),
        ("views:\n  crop_size_px: 100000\n", "views.crop_size_px"),
        ("motion:\n  workspace:\n    min_mm: [.nan, -600, 0]\n", "motion.workspace.min_mm.0"),
        ("safety:\n  max_force_n: .inf\n", "safety.max_force_n"),
        ("safety:\n  max_force_n: .nan\n", "safety.max_force_n"),
        ("cell:\n  cycle_time_s: 1.0e-9\n", "cell.cycle_time_s"),
        ("insertion:\n  n_id: 1000\n", "insertion.n_id"),
        ("detection:\n  overview_xy_mm: [.nan, 0.0]\n", "detection.overview_xy_mm.0"),
        ("sim:\n  peg_grasp_offset_mm: [.inf, 0.0]\n", "sim.peg_grasp_offset_mm.0"),
        ("sim:\n  seed: -1\n", "sim.seed"),
        ("insertion:\n  contact_force_n: 20.0\n", "must stay below safety.max_force_n"),
        ("insertion:\n  n_id: 2\n  n_se2: 2\n  n_id: 3\n", "insertion.n_id: duplicate key"),
        ("scoring:\n  remote:\n    api_key_env: 'A B'\n", "scoring.remote.api_key_env"),
    ],
)
def test_bad_numbers_and_duplicate_keys_in_a_config_are_bad_input(
    text: str, key: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = write(tmp_path / "cell.yaml", text)
    code, message = exit_code(capsys, "run", "--config", str(config), "--out", str(tmp_path / "o"))
    assert code == 2, message
    assert "cell.yaml" in message and key in message
    assert not (tmp_path / "o" / "summary.json").exists()


def test_a_huge_config_is_refused_at_once(tmp_path: Path) -> None:
    lines = "".join(f"# padding line {i:07d} of a hostile file\n" for i in range(250_000))
    path = write(tmp_path / "huge.yaml", "insertion:\n  n_id: 2\n" + lines)
    size = path.stat().st_size
    assert size > 9_000_000
    # Refused on its size as the file system reports it, before a byte is read or parsed.
    limit = f"huge.yaml: {size} bytes is larger than the limit of {MAX_CONFIG_BYTES}"
    with pytest.raises(ConfigError, match=re.escape(limit)):
        load_config(path)


def test_the_config_loader_uses_the_c_parser() -> None:
    from bt_insert import inputs

    assert inputs.HAS_C_LOADER  # PyYAML on PyPI ships libyaml wheels
    assert load_config(None) == Config()


# -- scene values ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "key"),
    [
        ({"plate__top_z_mm": float("nan")}, "plate.top_z_mm"),
        ({"plate__size_mm": [float("inf"), 50.0]}, "plate.size_mm.0"),
        ({"holes__2__outline": {"regular": {"sides": 100_000_000, "circumradius": 3.0}}}, "sides"),
        ({"holes__2__outline": {"circle": 1e6}}, "holes.2.outline.circle"),
        ({"holes__0__at": [float("nan"), 0.0]}, "holes.0.at.0"),
        ({"holes__2__outline": {"circle": 400.0}}, "a hole is at most"),
        ({"plate__placement__xy_mm": [900.0, 0.0]}, "outside motion.workspace"),
        ({"plate__placement__randomize__yaw_deg": [0.0, 1e300]}, "yaw_deg"),
    ],
)
def test_bad_numbers_in_a_scene_are_bad_input(
    changes: dict[str, object], key: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene = write(tmp_path / "scene.yaml", scene_text(**changes))
    code, message = exit_code(capsys, "run", "--scene", str(scene), "--out", str(tmp_path / "o"))
    assert code == 2, message
    assert key in message


def test_a_polygon_of_200k_vertices_is_refused_quickly(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from bt_insert.sim import shapes

    # The simple-polygon check is quadratic in the vertices: it must never see more than
    # the bound, whatever the file holds. Every polygon it is handed is counted.
    checked: list[int] = []
    is_self_intersecting = shapes.is_self_intersecting

    def counted(poly: np.ndarray) -> bool:
        checked.append(len(poly))
        return is_self_intersecting(poly)

    monkeypatch.setattr(shapes, "is_self_intersecting", counted)
    angles = np.linspace(0.0, 2 * np.pi, 200_000, endpoint=False)
    polygon = np.stack([5 * np.cos(angles), 5 * np.sin(angles)], axis=1).round(4).tolist()
    data = yaml.safe_load(scene_text())
    data["holes"][2]["outline"] = {"polygon": polygon}
    path = write(tmp_path / "scene.yaml", json.dumps(data))  # JSON is YAML, and more compact
    # Refused on its size, before it is read or parsed.
    size = path.stat().st_size
    limit = f"scene.yaml: {size} bytes is larger than the limit of {MAX_SCENE_BYTES}"
    with pytest.raises(InputError, match=re.escape(limit)):
        load_scene(path)
    small = json.dumps({**data, "holes": data["holes"][:2]})
    data["holes"][2]["outline"] = {"polygon": polygon[::100]}
    write(tmp_path / "mid.yaml", json.dumps(data))
    # Within the size limit, 2000 vertices are refused by the schema, before any check.
    with pytest.raises(InputError, match=r"holes\.2\.outline\.polygon: List should have at most"):
        load_scene(tmp_path / "mid.yaml")
    assert checked == []
    # Shapes are shared between placements of one entry: build these afresh, so the check
    # that counts them runs.
    clear_scene_cache()
    assert load_scene(write(tmp_path / "two.yaml", small)).holes
    assert checked and max(checked) <= MAX_POLYGON_VERTICES


def test_duplicate_keys_in_a_scene_are_bad_input(tmp_path: Path) -> None:
    text = (
        Path(THREE_HOLES)
        .read_text()
        .replace("  top_z_mm: 70.0\n", "  top_z_mm: 70.0\n  top_z_mm: 5.0\n")
    )
    with pytest.raises(InputError, match=r"scene.yaml: line \d+: plate.top_z_mm: duplicate key"):
        load_scene(write(tmp_path / "scene.yaml", text))


def test_out_of_range_seeds_are_refused_by_the_scene_loader() -> None:
    with pytest.raises(InputError, match="seed must be a non-negative integer"):
        load_scene("printed", seed=-1)
