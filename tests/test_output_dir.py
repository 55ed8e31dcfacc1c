"""The output folder: atomic writes that never follow symbolic links, one run at a time."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from three_holes import three_holes_config

from bt_insert.cell import Cell
from bt_insert.cli import main
from bt_insert.config import Config
from bt_insert.errors import DeviceError, InputError, Outcome
from bt_insert.factory import build_cell
from bt_insert.output_dir import (
    LOCK_NAME,
    OutputLock,
    open_new_text,
    prepare_dir,
    sub_dir,
    write_bytes,
    write_text,
)
from bt_insert.runner import run_episode


def test_atomic_write_replaces_a_symlink_and_leaves_its_target_alone(tmp_path: Path) -> None:
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    link = tmp_path / "out" / "summary.json"
    link.parent.mkdir()
    link.symlink_to(target)
    write_text(link, "{}")
    assert not link.is_symlink() and link.read_text() == "{}"
    assert target.read_text() == "keep me"
    assert [p.name for p in link.parent.iterdir()] == ["summary.json"]  # no temporary left


def test_a_growing_file_is_created_afresh_not_through_a_link(tmp_path: Path) -> None:
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    link = tmp_path / "ticks.jsonl"
    link.symlink_to(target)
    with open_new_text(link) as handle:
        handle.write("line\n")
    assert target.read_text() == "keep me" and link.read_text() == "line\n"


def test_a_symlinked_sub_folder_is_refused(tmp_path: Path) -> None:
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "snapshots").symlink_to(elsewhere)
    with pytest.raises(InputError, match="snapshots: is a symbolic link"):
        sub_dir(tmp_path / "out", "snapshots")
    with pytest.raises(InputError, match="not a plain folder name"):
        sub_dir(tmp_path / "out", "../x")


def test_a_failed_write_names_the_file_and_keeps_the_old_content(tmp_path: Path) -> None:
    path = write_bytes(tmp_path / "a.bin", b"old")
    with pytest.raises(InputError, match=r"missing/b\.bin: cannot write"):
        write_bytes(tmp_path / "missing" / "b.bin", b"new")
    assert path.read_bytes() == b"old"


def test_prepare_dir_reports_files_in_the_way(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="exists and is not a folder"):
        prepare_dir(tmp_path / "file")
    with pytest.raises(InputError, match="a parent of it is a file"):
        prepare_dir(tmp_path / "file" / "sub")
    assert prepare_dir(tmp_path / "new" / "deeper").is_dir()


@pytest.mark.episode
def test_symlinks_planted_in_out_are_not_followed_by_a_run(tmp_path: Path) -> None:
    out, victim = tmp_path / "out", tmp_path / "victim"
    out.mkdir()
    victim.mkdir()
    names = ["summary.json", "ticks.jsonl", "tree.dot", "tree.txt", "tree.svg", "tree.png"]
    for name in names:
        (victim / name).write_text("do not overwrite")
        (out / name).symlink_to(victim / name)
    config = three_holes_config(tree__max_ticks=30)
    result = run_episode(config, out, build_cell)
    assert result.outcome == Outcome.NOT_INSERTED
    for name in names:
        assert (victim / name).read_text() == "do not overwrite", name
        assert (out / name).is_file() and not (out / name).is_symlink(), name
    assert json.loads((out / "summary.json").read_text())["ticks"] == 30


@pytest.mark.episode
def test_a_second_run_on_the_same_out_is_refused(tmp_path: Path) -> None:
    out = prepare_dir(tmp_path / "out")
    with OutputLock(out):
        with pytest.raises(InputError, match="another run is writing into this folder"):
            run_episode(three_holes_config(), out, build_cell)
        # From another process, as two terminals would.
        script = (
            "import sys; from bt_insert.cli import main; "
            f"sys.exit(main(['run', '--out', {str(out)!r}]))"
        )
        done = subprocess.run(
            [sys.executable, "-c", script], capture_output=True, text=True, timeout=120
        )
        assert done.returncode == 2, done.stderr
        assert f"process {os.getpid()}" in done.stderr
    assert not (out / "summary.json").exists()
    # Released: the next run goes ahead.
    assert main(["run", "--out", str(out), "--tree", "perception"]) == 1
    assert (out / "summary.json").is_file() and (out / LOCK_NAME).is_file()


def _cannot_build(config: Config) -> Cell:
    raise DeviceError("no cell here")


def test_a_run_clears_what_an_earlier_run_left_in_its_folder(tmp_path: Path) -> None:
    out = prepare_dir(tmp_path / "out")
    with OutputLock(out):  # an earlier run held it (its lock file stays behind)
        pass
    for stale in ("snapshots/tick_000900.png", "views/call_0003/peg_cross.png", "tree.png"):
        (out / stale).parent.mkdir(parents=True, exist_ok=True)
        (out / stale).write_text("from the earlier run")
    (out / "notes.txt").write_text("mine")
    with pytest.raises(DeviceError, match="no cell here"):
        run_episode(three_holes_config(), out, _cannot_build)
    assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME, "notes.txt", "summary.json"]
    assert json.loads((out / "summary.json").read_text())["exit_code"] == 3


def test_a_folder_no_run_wrote_keeps_its_sub_folders_and_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = prepare_dir(tmp_path / "home")
    (out / "views").mkdir()
    (out / "views" / "holiday.png").write_text("not a run's")
    assert main(["run", "--out", str(out)]) == 2
    assert "holds views/, which no earlier run wrote" in capsys.readouterr().err
    assert (out / "views" / "holiday.png").read_text() == "not a run's"
    assert not (out / "summary.json").exists()
