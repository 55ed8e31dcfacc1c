"""Where evaluation episodes run: this process, a local process pool, or a Ray cluster.

An evaluation (``eval e2e``, and the sweeps and fault campaigns built on its episodes)
hands a :class:`Backend` a list of :class:`EpisodeJob` and a *job function*: a top-level
function that runs one job and returns an :class:`EpisodeResult`, the caller's record of
the episode plus the episode's files as bytes. Jobs and results are plain data, so they
cross process and machine boundaries; the driver writes every file under the run's
output folder itself, so no worker needs to see that folder (no shared filesystem).

Jobs that share a ``group`` run on one worker one after the other: an e2e placement's
pegs share the scene and the overview, which a worker then builds and ray-casts once.

A worker that dies (its process killed, its node lost) is retried once. On the local
pool the groups it was running run again, each alone in a fresh process; on Ray the
episode it was running (actors run their calls in order, so it is the first unfinished
one) is charged with the death and the group's unfinished episodes go to a fresh actor.
An episode whose worker dies a second time is reported as lost to the infrastructure,
and the evaluation goes on. An exception raised by the job function itself is reported
as a failed episode, not retried: the same job would raise again.

The Ray backend runs jobs in long-lived actors, one per CPU slot or, when the episodes
need a GPU (``--scorer vlm``), one per GPU: a scorer's model loads once per actor
(:mod:`bt_insert.scoring.factory` keeps it for the process) and serves every episode the
actor runs after.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import tempfile
import warnings
from abc import ABC, abstractmethod
from collections import Counter, deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from bt_insert.errors import InputError, Outcome
from bt_insert.interrupts import StopRequests
from bt_insert.output_dir import LOCK_NAME, sub_dir, write_bytes

BACKENDS = ("local", "ray")
STOP_POLL_S = 0.5
"""How often the Ray driver looks for SIGINT, SIGTERM or SIGHUP while it waits for results."""


@dataclass(frozen=True)
class EpisodeJob:
    """One episode to run, as plain data.

    Attributes:
        index: The caller's number of the episode.
        key: The episode's folder relative to the run's output folder
            (``episodes/p00-hdmi``); unique in a run.
        config: The episode's configuration as JSON data (``Config.model_dump(mode="json")``),
            validated again where it runs.
        seed: The episode's ``sim.seed``.
        group: Jobs of one group run on one worker, in order.
        destination: The folder the driver writes the files to; episode files that name
            their own paths (``summary.json``) name them there.
        payload: The caller's own plain data (e2e: the placement and the peg).
        carry: What the group's previous job handed on (:attr:`EpisodeResult.carry`),
            set by the backend as the job is dispatched; None for a group's first job.
    """

    index: int
    key: str
    config: dict[str, Any]
    seed: int
    group: int = 0
    destination: str = ""
    payload: dict[str, Any] = field(default_factory=dict)
    carry: dict[str, Any] | None = None


@dataclass
class EpisodeResult:
    """What a job function returns.

    Attributes:
        index: The job's index.
        record: The caller's record of the episode (picklable).
        files: The episode's files, path relative to its folder to content.
        carry: Plain data for the next job of the group (e2e's sequential mode: the
            cell's corrections), None to hand on nothing new.
    """

    index: int
    record: Any
    files: dict[str, bytes] = field(default_factory=dict)
    carry: dict[str, Any] | None = None


def handed_on(job: EpisodeJob, carry: dict[str, Any] | None) -> EpisodeJob:
    """The job with what the group's previous job handed on.

    Args:
        job: The next job of a group.
        carry: The carry so far (None: nothing).

    Returns:
        ``job`` with ``carry`` set.
    """
    return job if carry is None else replace(job, carry=carry)


JobFunction = Callable[[EpisodeJob], EpisodeResult]
ResultHandler = Callable[[EpisodeJob, Any], None]
LossHandler = Callable[[EpisodeJob, str, bool], None]
"""Called with the job, the reason and whether the infrastructure (not the episode) lost it."""


def run_in_scratch(job: EpisodeJob, body: Callable[[Path], Any]) -> EpisodeResult:
    """Runs an episode in a temporary folder and returns its record and files.

    Paths to the scratch folder in ``summary.json`` are rewritten to ``job.destination``,
    so the files the driver writes read as if the episode had run there.

    Args:
        job: The job.
        body: Runs the episode into the folder it is given and returns the record.

    Returns:
        The record and every file of the folder but the lock file.
    """
    with tempfile.TemporaryDirectory(prefix="bt-insert-episode-") as scratch:
        folder = Path(scratch) / "episode"
        record = body(folder)
        files = collect_files(folder)
    summary = files.get("summary.json")
    if summary is not None and job.destination:
        files["summary.json"] = _relocated_summary(summary, str(folder), job.destination)
    return EpisodeResult(job.index, record, files)


def collect_files(folder: Path) -> dict[str, bytes]:
    """Every regular file under a folder, by path relative to it (lock files left out).

    Args:
        folder: The folder (missing: no files).

    Returns:
        Relative POSIX path to content, sorted by path.
    """
    if not folder.is_dir():
        return {}
    return {
        path.relative_to(folder).as_posix(): path.read_bytes()
        for path in sorted(folder.rglob("*"))
        if path.is_file() and not path.is_symlink() and path.name != LOCK_NAME
    }


def _relocated_summary(data: bytes, scratch: str, destination: str) -> bytes:
    summary = json.loads(data)
    files = summary.get("files")
    if isinstance(files, dict):
        summary["files"] = {
            role: destination + path[len(scratch) :]
            if isinstance(path, str) and path.startswith(scratch)
            else path
            for role, path in files.items()
        }
    return json.dumps(summary, indent=2).encode("utf-8")


def write_episode_files(out_dir: Path, key: str, files: dict[str, bytes]) -> Path:
    """Writes an episode's files under the run's output folder (each file atomically).

    The names come from a worker, possibly another machine: each component must be a plain
    name, and a symbolic link on the way is refused.

    Args:
        out_dir: The run's output folder.
        key: The episode's folder relative to it.
        files: Relative path to content.

    Returns:
        The episode's folder.

    Raises:
        InputError: For a name that is not a plain relative path, or a folder that cannot
            be written.
    """
    folder = out_dir
    for part in key.split("/"):
        folder = sub_dir(folder, part)
    for name, data in files.items():
        *parents, leaf = name.split("/")
        target = folder
        for part in parents:
            target = sub_dir(target, part)
        if leaf in ("", ".", "..") or "\0" in leaf:
            raise InputError(f"{folder}: {name!r} is not a plain relative file name")
        write_bytes(target / leaf, data)
    return folder


def groups_in_order(jobs: Sequence[EpisodeJob]) -> list[list[EpisodeJob]]:
    """Jobs split by group, groups in the order of their first job, jobs in order.

    Args:
        jobs: The jobs.

    Returns:
        The groups.
    """
    groups: dict[int, list[EpisodeJob]] = {}
    for job in jobs:
        groups.setdefault(job.group, []).append(job)
    return list(groups.values())


class Backend(ABC):
    """Runs episode jobs somewhere and streams their results back to the driver."""

    name: str = ""

    @property
    @abstractmethod
    def workers(self) -> int:
        """Episodes that run side by side."""

    @abstractmethod
    def run(
        self,
        function: JobFunction,
        jobs: Sequence[EpisodeJob],
        out_dir: Path,
        on_result: ResultHandler,
        on_lost: LossHandler,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> Outcome | None:
        """Runs every job; writes each one's files under ``out_dir`` as it finishes.

        Args:
            function: The job function (a top-level function: it is pickled by reference).
            jobs: The jobs.
            out_dir: The run's output folder.
            on_result: Called with the job and its record when an episode finishes, after
                its files are written.
            on_lost: Called with the job, the reason and True when the infrastructure lost
                the episode (its worker died twice), False when the job function raised.
            should_stop: Asked after every result; True stops starting new episodes.

        Returns:
            ``INTERRUPTED``, ``TERMINATED`` or ``HANGUP`` when SIGINT, SIGTERM or SIGHUP
            stopped the driver
            (the episodes under way on other machines are abandoned), else None.
        """

    def describe(self) -> dict[str, Any]:
        """What ``results.json`` records of the backend."""
        return {"backend": self.name, "workers": self.workers}

    def close(self) -> None:  # noqa: B027 - most backends hold nothing
        """Releases what the backend holds (processes, a cluster connection)."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _deliver(
    out_dir: Path, job: EpisodeJob, result: EpisodeResult, on_result: ResultHandler
) -> None:
    write_episode_files(out_dir, job.key, result.files)
    on_result(job, result.record)


def _failure(error: BaseException) -> str:
    return f"the episode failed: {type(error).__name__}: {error}"


def run_group(
    function: JobFunction, jobs: Sequence[EpisodeJob]
) -> list[tuple[str, EpisodeResult | None, str | None]]:
    """Runs a group's jobs in order in this process (the local pool's unit of work).

    Args:
        function: The job function.
        jobs: The group.

    Returns:
        Per job its key and either its result or the reason it failed.
    """
    done: list[tuple[str, EpisodeResult | None, str | None]] = []
    carry: dict[str, Any] | None = None
    for job in jobs:
        try:
            result = function(handed_on(job, carry))
        except Exception as error:
            done.append((job.key, None, _failure(error)))
        else:
            carry = result.carry if result.carry is not None else carry
            done.append((job.key, result, None))
    return done


class LocalBackend(Backend):
    """This process (one worker) or a pool of spawned processes on this machine.

    Args:
        workers: Processes running episodes side by side; 1 runs them in this process.

    Raises:
        InputError: For fewer than one worker.
    """

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        if workers < 1:
            raise InputError(f"--workers must be >= 1, got {workers}")
        self._workers = workers

    @property
    def workers(self) -> int:
        return self._workers

    def run(
        self,
        function: JobFunction,
        jobs: Sequence[EpisodeJob],
        out_dir: Path,
        on_result: ResultHandler,
        on_lost: LossHandler,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> Outcome | None:
        if self._workers == 1:
            carries: dict[int, dict[str, Any]] = {}
            for job in jobs:
                try:
                    result = function(handed_on(job, carries.get(job.group)))
                except Exception as error:
                    on_lost(job, _failure(error), False)
                else:
                    if result.carry is not None:
                        carries[job.group] = result.carry
                    _deliver(out_dir, job, result, on_result)
                if should_stop():
                    break
            # An episode in this process notes the signal itself and returns interrupted.
            return None
        groups = groups_in_order(jobs)
        broken = self._run_pool(
            function, groups, min(self._workers, len(groups)), out_dir, on_result, on_lost
        )
        # A dead process breaks the whole pool: every episode it held is suspect, so each
        # runs again alone, which tells the episode that kills its process from bystanders.
        for job in (job for group in broken for job in group):
            if should_stop():
                break
            if self._run_pool(function, [[job]], 1, out_dir, on_result, on_lost):
                on_lost(job, "infrastructure: its worker process died twice", True)
        return None

    @staticmethod
    def _run_pool(
        function: JobFunction,
        groups: list[list[EpisodeJob]],
        workers: int,
        out_dir: Path,
        on_result: ResultHandler,
        on_lost: LossHandler,
    ) -> list[list[EpisodeJob]]:
        """Runs groups in a spawned pool; returns the groups whose process died."""
        broken: list[list[EpisodeJob]] = []
        # Spawned workers: the parent may hold threads (py_trees, CAN) that fork would copy.
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(workers, mp_context=context) as pool:
            pending: dict[Future[list[tuple[str, EpisodeResult | None, str | None]]], int] = {
                pool.submit(run_group, function, group): n for n, group in enumerate(groups)
            }
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    group = groups[pending.pop(future)]
                    try:
                        done = future.result()
                    except BrokenProcessPool:
                        broken.append(group)
                        continue
                    except Exception as error:
                        done = [(job.key, None, _failure(error)) for job in group]
                    by_key = {job.key: job for job in group}
                    for key, result, reason in done:
                        if result is None:
                            on_lost(by_key[key], reason or "the episode failed", False)
                        else:
                            _deliver(out_dir, by_key[key], result, on_result)
        return broken


class _EpisodeRunner:
    """The body of a Ray actor: runs jobs one after the other in one long-lived process."""

    def run(self, function: JobFunction, job: EpisodeJob) -> tuple[EpisodeResult | None, str]:
        try:
            return function(job), ""
        except Exception as error:
            return None, _failure(error)

    def pid(self) -> int:
        return os.getpid()


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise InputError(
            "--backend ray: ray is not installed; install the distributed extra "
            "(pip install -e '.[distributed]' in the bt_insert clone)"
        ) from None
    return ray


class RayBackend(Backend):
    """Episodes in long-lived Ray actors, on a cluster or a Ray instance started here.

    Args:
        address: ``--address``: ``auto``, ``ray://host:port`` or a head node's
            ``host:port``; None starts a Ray instance on this machine (unless this process
            is connected already, as in tests).
        workers: At most this many actors. There is one per CPU of the cluster; with
            ``gpus_per_worker`` one per GPU, or on a cluster without GPUs one per node
            that takes all of the node's CPUs (a model per CPU would not fit in memory).
        gpus_per_worker: GPUs each actor reserves (1 for a local VLM).

    Raises:
        InputError: If ray is missing, the cluster cannot be reached, or ``workers < 1``.
    """

    name = "ray"

    def __init__(
        self, address: str | None = None, workers: int | None = None, gpus_per_worker: float = 0.0
    ) -> None:
        if workers is not None and workers < 1:
            raise InputError(f"--workers must be >= 1, got {workers}")
        self._ray = ray = _import_ray()
        self._address = address
        self._started = False
        if not ray.is_initialized():
            try:
                ray.init(
                    address=address,
                    num_cpus=workers if address is None else None,
                    include_dashboard=False,
                    configure_logging=False,
                    log_to_driver=False,
                    # Ray starts workers at nice 15; a Ray started for this evaluation
                    # alone runs them at the local pool's priority (a cluster keeps its own).
                    _system_config={"worker_niceness": 0} if address is None else None,
                )
            except (ConnectionError, RuntimeError, ValueError) as error:
                raise InputError(f"--address {address}: cannot connect to Ray: {error}") from None
            self._started = True
        self._slots = self._actor_options(ray, workers, gpus_per_worker)
        self._actor_class = ray.remote(max_restarts=0)(_EpisodeRunner)

    @staticmethod
    def _actor_options(
        ray: Any, workers: int | None, gpus_per_worker: float
    ) -> list[dict[str, Any]]:
        """The Ray options of each actor: one per CPU, per GPU, or per node for a CPU model."""
        resources = ray.cluster_resources()
        gpus = float(resources.get("GPU", 0.0))
        if gpus_per_worker > 0 and gpus > 0:
            slots = int(gpus // gpus_per_worker)
            if slots < 1:
                raise InputError(
                    f"--backend ray: the cluster has {gpus} GPU(s), below one worker's"
                )
            options: list[dict[str, Any]] = [{"num_cpus": 1, "num_gpus": gpus_per_worker}] * slots
        elif gpus_per_worker > 0:
            from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

            # No GPU: one model per node, on all of its CPUs, not one copy per CPU.
            warnings.warn(
                "--backend ray: the cluster has no GPU; one worker per node runs the "
                "scorer's model on the node's CPUs",
                stacklevel=3,
            )
            options = [
                {
                    "num_cpus": node["Resources"]["CPU"],
                    "scheduling_strategy": NodeAffinitySchedulingStrategy(
                        node["NodeID"], soft=True
                    ),
                }
                for node in ray.nodes()
                if node.get("Alive") and node.get("Resources", {}).get("CPU")
            ]
        else:
            options = [{"num_cpus": 1}] * max(1, int(resources.get("CPU", 1)))
        return options[:workers] if workers is not None else options

    @property
    def workers(self) -> int:
        return len(self._slots)

    def describe(self) -> dict[str, Any]:
        return {
            **super().describe(),
            "address": self._address,
            "gpus_per_worker": float(self._slots[0].get("num_gpus", 0.0)) if self._slots else 0.0,
        }

    def _new_actor(self, slot: int) -> Any:
        return self._actor_class.options(**self._slots[slot]).remote()

    def run(
        self,
        function: JobFunction,
        jobs: Sequence[EpisodeJob],
        out_dir: Path,
        on_result: ResultHandler,
        on_lost: LossHandler,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> Outcome | None:
        ray = self._ray
        deaths_of = (
            ray.exceptions.RayActorError,
            ray.exceptions.WorkerCrashedError,
            ray.exceptions.ObjectLostError,
            ray.exceptions.NodeDiedError,
            ray.exceptions.OwnerDiedError,
        )
        queue = deque(groups_in_order(jobs))
        actors = [self._new_actor(slot) for slot in range(min(self.workers, len(queue)))]
        idle = list(range(len(actors)))
        pending: dict[Any, tuple[int, EpisodeJob]] = {}
        unfinished: dict[int, list[EpisodeJob]] = {}
        deaths: Counter[str] = Counter()
        stopping = False

        def submit_next(slot: int) -> None:
            # One call in flight per actor: when it dies, the call that killed it is known
            # (a reply sent just before a death may never arrive, so calls queued behind a
            # finished one could not be told apart from it).
            if unfinished[slot] and not stopping:
                pending[actors[slot].run.remote(function, unfinished[slot][0])] = (
                    slot,
                    unfinished[slot][0],
                )
            else:
                unfinished.pop(slot, None)
                idle.append(slot)

        def finish(slot: int, job: EpisodeJob, answer: tuple[EpisodeResult | None, str]) -> None:
            nonlocal stopping
            unfinished[slot].remove(job)
            result, reason = answer
            carry = job.carry if result is None or result.carry is None else result.carry
            if unfinished[slot]:
                # Handed on with the job itself: a fresh actor after a death gets it too.
                unfinished[slot][0] = handed_on(unfinished[slot][0], carry)
            if result is None:
                on_lost(job, reason, False)
            else:
                _deliver(out_dir, job, result, on_result)
            stopping = stopping or should_stop()
            submit_next(slot)

        def died(slot: int, error: BaseException) -> None:
            left = unfinished.pop(slot, [])
            if left:
                culprit = left[0]
                deaths[culprit.key] += 1
                if deaths[culprit.key] >= 2:
                    reason = f"infrastructure: its worker died twice ({type(error).__name__})"
                    on_lost(culprit, reason, True)
                    left = left[1:]
            if left:
                queue.appendleft(left)
            ray.kill(actors[slot])
            actors[slot] = self._new_actor(slot)
            if slot not in idle:
                idle.append(slot)

        # The stop signals reach the driver only: it stops the actors and reports the signal.
        with StopRequests() as stops:
            try:
                while (pending or (queue and not stopping)) and not stops.requested:
                    while idle and queue and not stopping:
                        slot = idle.pop(0)
                        unfinished[slot] = list(queue.popleft())
                        submit_next(slot)
                    if not pending:
                        break
                    ready, _ = ray.wait(list(pending), num_returns=1, timeout=STOP_POLL_S)
                    if not ready:
                        continue
                    slot, job = pending.pop(ready[0])
                    try:
                        answer = ray.get(ready[0])
                    except deaths_of as error:
                        died(slot, error)
                        continue
                    finish(slot, job, answer)
                    if stopping:
                        queue.clear()
            finally:
                for actor in actors:
                    ray.kill(actor)
        return stops.outcome

    def close(self) -> None:
        if self._started:
            self._ray.shutdown()
            self._started = False


def make_backend(
    name: str,
    *,
    workers: int | None = None,
    address: str | None = None,
    gpus_per_worker: float = 0.0,
) -> Backend:
    """The backend named on the command line.

    Args:
        name: ``local`` or ``ray``.
        workers: ``--workers`` (local default 1; Ray default every CPU or GPU).
        address: ``--address`` (Ray only).
        gpus_per_worker: GPUs per Ray actor (1 when the scorer is ``vlm``).

    Returns:
        The backend (a context manager that releases it).

    Raises:
        InputError: For an unknown backend, an address without Ray, or a backend that
            cannot start.
    """
    if name == "local":
        if address is not None:
            raise InputError("--address needs --backend ray")
        return LocalBackend(1 if workers is None else workers)
    if name == "ray":
        return RayBackend(address, workers, gpus_per_worker)
    raise InputError(f"--backend: unknown backend {name!r}, expected {' or '.join(BACKENDS)}")
