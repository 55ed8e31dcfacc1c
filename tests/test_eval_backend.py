"""Evaluation backends: jobs, files shipped to the driver, worker deaths, Ray equals local."""

from __future__ import annotations

import json
import os
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from bt_insert.errors import InputError
from bt_insert.eval.backend import (
    EpisodeJob,
    EpisodeResult,
    LocalBackend,
    collect_files,
    make_backend,
    run_in_scratch,
    write_episode_files,
)

TESTS = Path(__file__).resolve().parent
BLOCK_TIMEOUT_S = 120.0


def dying_job(job: EpisodeJob) -> EpisodeResult:
    """A job function whose process dies: once (then it succeeds) or every time."""
    die = job.payload.get("die")
    marker = Path(job.payload.get("marker", "/nonexistent"))
    if die == "always" or (die == "once" and not marker.exists()):
        if die == "once":
            marker.write_text("died once")
        os._exit(17)
    if die == "raise":
        raise ValueError("a bug in the episode")
    if die == "terminate":
        os.kill(int(job.payload["driver"]), signal.SIGTERM)
    if die == "hold":
        # Held until the driver, stopping, kills the actor (bounded: a driver that never
        # stops fails the test instead of hanging it).
        threading.Event().wait(BLOCK_TIMEOUT_S)
    return EpisodeResult(job.index, {"key": job.key}, {"notes/seen.txt": job.key.encode()})


def counting_job(job: EpisodeJob) -> EpisodeResult:
    """A job that hands on the keys of its group's earlier jobs, plus its own."""
    seen = [*(job.carry or {}).get("seen", []), job.key]
    return EpisodeResult(job.index, {"seen": seen}, carry={"seen": seen})


def _chained_jobs() -> list[EpisodeJob]:
    return [
        EpisodeJob(index=n, key=f"episodes/e{n}", config={}, seed=n, group=n % 2) for n in range(5)
    ]


def _run_chained(backend: Any, out: Path) -> dict[int, Any]:
    done: dict[int, Any] = {}
    backend.run(
        counting_job,
        _chained_jobs(),
        out,
        lambda job, record: done.__setitem__(job.index, record),
        lambda job, reason, infrastructure: pytest.fail(reason),
    )
    return done


CHAINED = {
    0: {"seen": ["episodes/e0"]},
    1: {"seen": ["episodes/e1"]},
    2: {"seen": ["episodes/e0", "episodes/e2"]},
    3: {"seen": ["episodes/e1", "episodes/e3"]},
    4: {"seen": ["episodes/e0", "episodes/e2", "episodes/e4"]},
}
"""Each job sees what the earlier jobs of its group (the same parity) handed on."""


@pytest.mark.parametrize("workers", [1, 2])
def test_a_group_hands_each_job_what_the_one_before_left(tmp_path: Path, workers: int) -> None:
    assert _run_chained(LocalBackend(workers=workers), tmp_path / "out") == CHAINED


def _jobs(tmp_path: Path) -> list[EpisodeJob]:
    plans = [("once", 0), ("always", 0), (None, 1), ("raise", 2)]
    return [
        EpisodeJob(
            index=n,
            key=f"episodes/e{n}",
            config={},
            seed=n,
            group=group,
            payload={"die": die, "marker": str(tmp_path / f"marker{n}")},
        )
        for n, (die, group) in enumerate(plans)
    ]


def _run(backend: Any, jobs: list[EpisodeJob], out: Path) -> tuple[dict[int, Any], dict[int, Any]]:
    done: dict[int, Any] = {}
    lost: dict[int, Any] = {}
    backend.run(
        dying_job,
        jobs,
        out,
        lambda job, record: done.__setitem__(job.index, record),
        lambda job, reason, infrastructure: lost.__setitem__(job.index, (reason, infrastructure)),
    )
    return done, lost


def _check_deaths(done: dict[int, Any], lost: dict[int, Any], out: Path) -> None:
    # Died once: run again and kept; died twice: lost to the infrastructure; raised: failed.
    assert sorted(done) == [0, 2] and done[0] == {"key": "episodes/e0"}
    assert lost[1][1] is True and "died twice" in lost[1][0]
    assert lost[3] == ("the episode failed: ValueError: a bug in the episode", False)
    assert (out / "episodes" / "e2" / "notes" / "seen.txt").read_text() == "episodes/e2"
    assert not (out / "episodes" / "e1").exists()


def test_files_come_back_and_summary_paths_name_the_destination(tmp_path: Path) -> None:
    job = EpisodeJob(0, "episodes/p00-hdmi", {}, 0, destination=str(tmp_path / "final"))

    def body(folder: Path) -> str:
        (folder / "views").mkdir(parents=True)
        (folder / "views" / "a.png").write_bytes(b"\x89PNG")
        (folder / ".bt-insert.lock").write_text("")
        files = {"log": str(folder / "ticks.jsonl"), "elsewhere": "/data/x"}
        (folder / "summary.json").write_text(json.dumps({"files": files}))
        return "record"

    result = run_in_scratch(job, body)
    assert result.record == "record" and sorted(result.files) == ["summary.json", "views/a.png"]
    summary = json.loads(result.files["summary.json"])
    assert summary["files"] == {
        "log": str(tmp_path / "final" / "ticks.jsonl"),
        "elsewhere": "/data/x",
    }
    folder = write_episode_files(tmp_path / "out", job.key, result.files)
    assert collect_files(folder) == result.files


@pytest.mark.parametrize("name", ["../escape.txt", "views/../../x", "/etc/passwd", "a//b"])
def test_file_names_from_a_worker_must_be_plain(tmp_path: Path, name: str) -> None:
    with pytest.raises(InputError, match="plain"):
        write_episode_files(tmp_path, "episodes/e0", {name: b"x"})
    assert not (tmp_path.parent / "escape.txt").exists()


def test_backend_options_are_checked() -> None:
    with pytest.raises(InputError, match="--address needs --backend ray"):
        make_backend("local", address="auto")
    with pytest.raises(InputError, match="unknown backend 'dask'"):
        make_backend("dask")
    with pytest.raises(InputError, match="--workers must be >= 1"):
        make_backend("local", workers=0)


@pytest.mark.episode
def test_a_dying_local_worker_is_retried_once(tmp_path: Path) -> None:
    jobs = _jobs(tmp_path)
    done, lost = _run(LocalBackend(workers=2), jobs, tmp_path / "out")
    _check_deaths(done, lost, tmp_path / "out")


@pytest.fixture(scope="module")
def local_ray() -> Iterator[Any]:
    ray = pytest.importorskip("ray")
    # Workers import this module's job functions by name.
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        configure_logging=False,
        log_to_driver=False,
        runtime_env={"env_vars": {"PYTHONPATH": str(TESTS)}},
    )
    try:
        yield ray
    finally:
        ray.shutdown()


@pytest.mark.episode
def test_a_dying_ray_worker_is_retried_once(local_ray: Any, tmp_path: Path) -> None:
    backend = make_backend("ray")
    assert backend.workers == 2 and backend.describe()["backend"] == "ray"
    done, lost = _run(backend, _jobs(tmp_path), tmp_path / "out")
    _check_deaths(done, lost, tmp_path / "out")


def test_a_ray_group_hands_each_job_what_the_one_before_left(
    local_ray: Any, tmp_path: Path
) -> None:
    assert _run_chained(make_backend("ray"), tmp_path / "out") == CHAINED


@pytest.mark.episode
def test_a_model_on_a_cluster_without_gpus_loads_once_per_node(
    local_ray: Any, tmp_path: Path
) -> None:
    with pytest.warns(UserWarning, match="one worker per node"):
        backend = make_backend("ray", gpus_per_worker=1.0)
    # This Ray instance is one node of 2 CPUs: one actor takes both.
    assert backend.workers == 1 and backend.describe()["gpus_per_worker"] == 0.0
    jobs = [EpisodeJob(n, f"episodes/e{n}", {}, n, group=n) for n in range(2)]
    done, lost = _run(backend, jobs, tmp_path)
    assert sorted(done) == [0, 1] and not lost


@pytest.mark.episode
def test_sigterm_stops_the_ray_driver_and_is_reported(local_ray: Any, tmp_path: Path) -> None:
    from bt_insert.errors import Outcome

    jobs = [
        EpisodeJob(n, f"episodes/e{n}", {}, n, group=n, payload={"die": die, "driver": os.getpid()})
        for n, die in enumerate(["terminate", "hold", "hold", "hold"])
    ]
    done: list[int] = []
    before = signal.getsignal(signal.SIGTERM)
    outcome = make_backend("ray").run(
        dying_job, jobs, tmp_path, lambda job, _: done.append(job.index), lambda *_: None
    )
    assert outcome == Outcome.TERMINATED and len(done) < len(jobs)
    assert signal.getsignal(signal.SIGTERM) == before


def _comparable(value: Any) -> Any:
    # Everything but wall-clock durations (and the per-phase CPU profile) must repeat.
    if isinstance(value, dict):
        return {k: _comparable(v) for k, v in value.items() if "wall" not in k and k != "phases"}
    if isinstance(value, list):
        return [_comparable(v) for v in value]
    return value


@pytest.mark.episode
def test_ray_gives_the_episodes_of_the_local_backend(local_ray: Any, tmp_path: Path) -> None:
    from bt_insert.cli import main
    from bt_insert.eval.e2e import run_e2e

    # The Ray leg goes through the command line, which joins the Ray instance running here.
    # The ideal cell: the same code paths, shorter episodes (no spiral search).
    episodes = ["--placements", "1", "--seed", "4", "--peg", "usb-c", "--peg", "dc-jack"]
    episodes += ["--preset", "ideal"]
    assert main(["eval", "e2e", *episodes, "--backend", "ray", "--out", str(tmp_path / "ray")]) == 0
    ray_files = {"results": tmp_path / "ray" / "results.json"}
    ray_results = json.loads(ray_files["results"].read_text())
    local, local_files = run_e2e(
        tmp_path / "local",
        placements=1,
        seed=4,
        pegs=["usb-c", "dc-jack"],
        preset="ideal",
        progress=False,
    )
    assert ray_results["run"]["backend"] == "ray" and ray_results["complete"]
    assert _comparable(ray_results["episodes"]) == _comparable(local["episodes"])
    drop = ("run",)
    assert {k: v for k, v in ray_results.items() if k not in drop} | {"episodes": None} == {
        k: v for k, v in local.items() if k not in drop
    } | {"episodes": None}
    for peg in ("usb-c", "dc-jack"):
        episode = Path("episodes") / f"p00-{peg}"
        shipped = collect_files(tmp_path / "ray" / episode)
        written = collect_files(tmp_path / "local" / episode)
        assert sorted(shipped) == sorted(written) and "overview.png" in shipped
        summary = json.loads(shipped["summary.json"])
        assert summary["files"]["log"] == str(tmp_path / "ray" / episode / "ticks.jsonl")
        assert _comparable(summary) == _comparable(json.loads(written["summary.json"])) | {
            "files": _comparable(summary["files"])
        }
    assert ray_results["run"]["workers"] == 2 and local_files["results"].is_file()


def test_the_command_line_checks_the_backend_options(capsys: pytest.CaptureFixture[str]) -> None:
    from bt_insert.cli import main

    assert main(["eval", "e2e", "--address", "auto", "--out", "/nonexistent/x"]) == 2
    assert "--address needs --backend ray" in capsys.readouterr().err
