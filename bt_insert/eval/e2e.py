"""The end-to-end benchmark: the full insertion tree on every (placement, peg) pair.

A *placement* is one seeded random pose of the scene's plate (``sim.seed``); for every
placement, each peg of the scene that mates a hole (the scene file's plugs, else the
holes' negatives) is held in turn and the whole tree runs in lockstep simulation, as in the
paper's 12 placements x 5 pegs. The cell's errors follow
``sim.preset`` (``realistic`` unless ``--preset`` or the configuration says otherwise; see
:mod:`bt_insert.sim.errors`): every placement draws its own calibration and robot accuracy
field, shared by its pegs (unless ``sim.errors.session_seed`` pins one session for the
whole run), and every episode its own grasp.

Every attempt is judged against the simulator's truth, not the executive's belief: the
hole an attempt went to is the scene hole nearest its target, and its yaw is right when
the peg's footprint matches the hole's outline modulo the hole's rotational symmetry. An
episode succeeds when the executive reports an insertion into a mating hole and the
simulator agrees that the peg is seated in one. Failed attempts are attributed to one
cause:

* ``identification``: the attempt went to a hole that does not mate the peg (or to none);
* ``yaw``: a mating hole, but the peg truly stood further from a mating yaw than the
  hole's lead-in can turn it (``capture_yaw_deg`` of the attempt's truth: the clearance
  plus chamfer over the hole's radius): whether from the scorer's hypothesis, a flip, or
  the in-hand estimate;
* ``localisation``: a mating hole and a yaw within the lead-in, but the peg truly stood
  further off the opening than the spiral reaches (``insertion.spiral.max_radius_mm``
  plus the hole's clearance and chamfer);
* ``spiral``: a mating hole, yaw and a reachable offset, but approach, contact or the
  spiral search failed;
* ``seating``: the peg entered its mating hole, but the force-limited push did not seat
  it or the verification found it not seated;
* ``false_success``: the executive reported the peg inserted in a mating hole, but the
  simulator's truth says it is not seated in one;
* ``safety``: a safety rule halted motion;
* ``detection``: no attempt was made at all (no candidate hole survived perception);
* ``error``: the episode stopped on an error (a device or input fault, or an exception);
  it is recorded and the benchmark goes on;
* ``infrastructure``: the worker running the episode died, and died again when the
  episode was retried (see :mod:`bt_insert.eval.backend`); the episode says nothing about
  the executive.

Episodes are isolated: whatever one of them raises, it is recorded as an ``error``
episode with the exception, and ``results.json`` is rewritten after every episode (with
``complete: false`` until the last), so a run stopped half way keeps what it measured.
SIGINT, SIGTERM or SIGHUP ends the episode under way (its robot brakes, its files are
written) and the run stops there with ``stopped`` naming the signal.

Episodes run on a :class:`~bt_insert.eval.backend.Backend`: in this process, a local
process pool (``--workers``) or Ray actors (``--backend ray``). Each one is an
:class:`~bt_insert.eval.backend.EpisodeJob` (:func:`episode_job`) run by
:func:`run_episode_job`, which returns the judged episode and its files; the driver
writes the files under ``--out``. Sweeps and fault campaigns run their episodes through
the same two functions, so every backend serves them too.

Every episode also carries its error budget (:meth:`bt_insert.sim.cell.SimGroundTruth.
error_budget`: localisation, yaw and in-hand estimate errors, the insertion offset, the
spiral radius, forces); the results give the median, 95th percentile and maximum of each
over the episodes, and ``error_budget.png`` their histograms. A success rate without its
error budget cannot be compared with a real cell's.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from bt_insert.config import SCORERS, SIM_PRESETS, Config, with_overrides
from bt_insert.errors import DeviceError, InputError, Outcome, SafetyAbort
from bt_insert.eval.backend import Backend, EpisodeJob, EpisodeResult, LocalBackend, run_in_scratch
from bt_insert.eval.progress import progress_bar, progress_note
from bt_insert.output_dir import OutputLock, prepare_dir, write_text
from bt_insert.records import AttemptRecord
from bt_insert.sim.errors import noise_profile
from bt_insert.sim.scene import Scene
from bt_insert.sim.scene_file import load_scene

CAUSES = (
    "identification",
    "yaw",
    "localisation",
    "spiral",
    "seating",
    "false_success",
    "safety",
    "detection",
    "error",
    "infrastructure",
)
SEATING_STEPS = ("seat", "verify")
"""Attempt outcomes of the steps after the peg entered its hole."""
YAW_TOLERANCE_DEG = 20.0
"""Without the simulator's per-attempt truth, a hypothesis this close to a mating yaw is right."""
HOLE_REACH_MARGIN_MM = 5.0
"""An attempt targets a hole when its target lies within the hole's radius plus this."""
CORRECTIONS_FILE = "corrections.json"
"""The cell's corrections file a sequential episode starts from and hands on (a copy is
kept in each episode's folder)."""
PLACEMENT_SEED_STRIDE = 1000
"""Placement ``p`` of a run with ``--seed S`` uses ``sim.seed = S * stride + p``."""


@dataclass(frozen=True)
class EpisodeSpec:
    """One (placement, peg) pair of the benchmark.

    Attributes:
        index: Position in the run (results are ordered by it).
        placement: Placement number, 0-based.
        seed: ``sim.seed`` of the placement.
        peg: Name of the hole whose mating peg is held.
    """

    index: int
    placement: int
    seed: int
    peg: str

    @property
    def folder(self) -> str:
        """Sub-folder of the episode's files."""
        return f"p{self.placement:02d}-{self.peg}"


@dataclass(frozen=True)
class Tolerances:
    """What the cell absorbs by itself: errors within these are not the attempt's cause.

    The yaw a hole's lead-in corrects depends on the hole, so it comes with each attempt's
    truth (``capture_yaw_deg``), not from here.

    Attributes:
        spiral_radius_mm: Largest offset the spiral search reaches.
    """

    spiral_radius_mm: float

    @classmethod
    def of(cls, config: Config) -> Tolerances:
        """The tolerances of an episode's configuration.

        Args:
            config: The episode's configuration.

        Returns:
            ``insertion.spiral.max_radius_mm``.
        """
        return cls(config.insertion.spiral.max_radius_mm)


@dataclass(frozen=True)
class AttemptVerdict:
    """One attempt judged against the simulator's truth.

    Attributes:
        hole: Scene hole the attempt went to, None when it was near no hole.
        yaw_rank: Rank of the yaw hypothesis tried.
        yaw_error_deg: Distance of the peg yaw hypothesis (plus the true grasp yaw) from the
            nearest mating yaw of that hole.
        outcome: The executive's outcome of the attempt.
        cause: Failure cause (one of :data:`CAUSES`), None when it inserted into the mate.
        insertion_yaw_error_deg: The peg's true yaw at the approach pose against that hole.
        insertion_offset_mm: The peg's true offset at the approach pose from that hole.
    """

    hole: str | None
    yaw_rank: int
    yaw_error_deg: float | None
    outcome: str
    cause: str | None
    insertion_yaw_error_deg: float | None = None
    insertion_offset_mm: float | None = None


@dataclass
class EpisodeSummary:
    """One episode, judged.

    Attributes:
        placement: Placement number.
        seed: ``sim.seed``.
        peg: Peg held.
        outcome: Executive's outcome (``inserted``, ``not_inserted``, ``safety_abort``).
        success: Inserted into the mating hole.
        first_attempt: Inserted into the mating hole on the first attempt.
        attempts: Every attempt, judged.
        first_cause: Cause of the first attempt's failure, None when it succeeded.
        final_cause: Cause of the episode's failure after the retries, None on success.
        clock_s: Episode duration on the simulated clock (0 when it stopped on an error).
        reason: Executive's one-line reason.
        exit_code: The exit code ``bt-insert run`` gives for the episode.
        error_budget: The episode's error budget (None when it stopped on an error).
        phase_clock_s: Cell time per phase (behaviour names without their hole and yaw
            numbers: ``Spiral``, ``Touch Plate``, ``Capture Views``...).
        corrections_samples: Verified insertions the cell's corrections held when the
            episode began (sequential runs), 0 without corrections.
    """

    placement: int
    seed: int
    peg: str
    outcome: str
    success: bool
    first_attempt: bool
    attempts: list[AttemptVerdict]
    first_cause: str | None
    final_cause: str | None
    clock_s: float
    reason: str
    exit_code: int = 0
    error_budget: dict[str, Any] | None = None
    phase_clock_s: dict[str, float] = field(default_factory=dict)
    corrections_samples: int = 0
    wall_s: float = field(default=0.0, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary (without the wall time, which differs run to run)."""
        data = asdict(self)
        data.pop("wall_s")
        return data


def nearest_hole(scene: Scene, xy: Sequence[float]) -> str | None:
    """The scene hole whose opening a point is aimed at.

    Args:
        scene: The scene.
        xy: World point, mm.

    Returns:
        The nearest hole's name when the point lies within its radius plus
        :data:`HOLE_REACH_MARGIN_MM`, else None.
    """
    hole = scene.hole_at(xy, HOLE_REACH_MARGIN_MM)
    return None if hole is None else hole.name


def _names(mates: str | Sequence[str]) -> frozenset[str]:
    return frozenset((mates,) if isinstance(mates, str) else mates)


def judge_attempt(
    attempt: AttemptRecord,
    scene: Scene,
    mates: str | Sequence[str],
    grasp_yaw: float = 0.0,
    truth: dict[str, Any] | None = None,
    tolerances: Tolerances | None = None,
) -> AttemptVerdict:
    """Judges one attempt against the scene's truth.

    With the simulator's truth of the attempt (where the peg truly stood at the approach
    pose) and the cell's tolerances, a yaw is wrong when the compliance could not absorb
    it and an offset when the spiral could not reach it; without them, a hypothesis more
    than :data:`YAW_TOLERANCE_DEG` from a mating yaw is wrong and any other failure on
    the right hole is the spiral's.

    Args:
        attempt: The executive's record.
        scene: The true scene of the episode.
        mates: Name (or names) of the holes the peg held mates.
        grasp_yaw: Yaw of the peg in the gripper, radians.
        truth: The attempt's entry of the error budget's ``attempts``
            (:meth:`bt_insert.sim.cell.SimGroundTruth.attempt_truth`), if known.
        tolerances: The cell's tolerances, needed with ``truth``.

    Returns:
        The verdict.
    """
    hole_name = nearest_hole(scene, attempt.target_xyz[:2])
    error = None
    if hole_name is not None:
        error = scene.hole(hole_name).yaw_error_deg(attempt.world_yaw + grasp_yaw)
    known = truth is not None and tolerances is not None and truth.get("hole") == hole_name
    true_yaw = truth.get("insertion_yaw_error_deg") if known and truth else None
    true_offset = truth.get("insertion_offset_mm") if known and truth else None
    if attempt.outcome == "safety":
        cause: str | None = "safety"
    elif hole_name not in _names(mates):
        cause = "identification"
    elif attempt.outcome == "inserted":
        cause = None
    elif attempt.outcome in SEATING_STEPS:
        cause = "seating"
    elif true_yaw is not None and tolerances is not None:
        capture = float((truth or {}).get("capture_mm") or 0.0)
        capture_yaw = (truth or {}).get("capture_yaw_deg")
        if capture_yaw is not None and true_yaw > float(capture_yaw):
            cause = "yaw"
        elif true_offset is not None and true_offset > tolerances.spiral_radius_mm + capture:
            cause = "localisation"
        else:
            cause = "spiral"
    elif error is not None and error > YAW_TOLERANCE_DEG:
        cause = "yaw"
    else:
        cause = "spiral"
    return AttemptVerdict(
        hole_name,
        attempt.yaw_rank,
        None if error is None else round(error, 3),
        attempt.outcome,
        cause,
        None if true_yaw is None else float(true_yaw),
        None if true_offset is None else float(true_offset),
    )


def confirm_insertion(
    verdicts: Sequence[AttemptVerdict],
    outcome: str,
    inserted_hole: str | None,
    mates: str | Sequence[str],
) -> tuple[list[AttemptVerdict], bool]:
    """Checks the executive's claim of an insertion against the simulator's truth.

    Args:
        verdicts: Judged attempts in order.
        outcome: Executive's episode outcome.
        inserted_hole: The mating hole the simulator sees the peg seated in at the end, or
            None.
        mates: Name (or names) of the holes the peg mates.

    Returns:
        The verdicts, the inserting one's cause set to ``false_success`` when the truth
        disagrees, and whether the episode succeeded (claimed and confirmed).
    """
    claimed = outcome == "inserted" and any(v.cause is None for v in verdicts)
    if not claimed or inserted_hole in _names(mates):
        return list(verdicts), claimed
    return [
        replace(v, cause="false_success") if v.outcome == "inserted" and v.cause is None else v
        for v in verdicts
    ], False


def final_cause(
    verdicts: Sequence[AttemptVerdict], outcome: str, mates: str | Sequence[str]
) -> str:
    """Why an episode that did not succeed failed, after all its retries.

    Args:
        verdicts: Judged attempts in order.
        outcome: Executive's episode outcome.
        mates: Name (or names) of the holes the peg mates.

    Returns:
        One of :data:`CAUSES`: safety when any safety rule fired, false_success when the
        executive claimed an insertion the truth does not confirm, detection without
        attempts, identification when no attempt reached a mating hole; else the cause
        of the attempt on a mating hole that got furthest: seating before spiral before
        localisation before yaw.
    """
    if outcome in ("error", "bad_input", "interrupted"):
        return "error"
    if outcome == "safety_abort" or any(v.cause == "safety" for v in verdicts):
        return "safety"
    if any(v.cause == "false_success" for v in verdicts):
        return "false_success"
    if not verdicts:
        return "detection"
    on_mate = [v for v in verdicts if v.hole in _names(mates)]
    if not on_mate:
        return "identification"
    causes = {v.cause for v in on_mate}
    for cause in ("seating", "spiral", "localisation"):
        if cause in causes:
            return cause
    return "yaw" if "yaw" in causes else "spiral"


def episode_specs(
    scene_name: str, placements: int, seed: int, pegs: Sequence[str] | None = None
) -> list[EpisodeSpec]:
    """The (placement, peg) pairs of a run, placement-major.

    Args:
        scene_name: Built-in scene or YAML file.
        placements: Number of placements (>= 1).
        seed: Run seed.
        pegs: Pegs to hold (a decoy among them too); every peg of the scene that mates a
            hole when None.

    Returns:
        The episode specs.

    Raises:
        InputError: For a bad scene, count or peg name.
    """
    if placements < 1:
        raise InputError(f"--placements must be >= 1, got {placements}")
    scene = load_scene(scene_name, seed=seed, randomize=False)
    names = [p.name for p in scene.pegs]
    chosen = list(pegs) if pegs else [p.name for p in scene.pegs if not p.is_decoy]
    unknown = [p for p in chosen if p not in names]
    if unknown:
        raise InputError(
            f"--peg: scene {scene.name!r} has no pegs {unknown} (pegs: {', '.join(names)})"
        )
    specs: list[EpisodeSpec] = []
    for placement in range(placements):
        for peg in chosen:
            specs.append(
                EpisodeSpec(len(specs), placement, seed * PLACEMENT_SEED_STRIDE + placement, peg)
            )
    return specs


def episode_config(
    base: Config, scene_name: str, spec: EpisodeSpec, scorer: str, preset: str | None = None
) -> Config:
    """The configuration of one episode.

    Args:
        base: Configuration to start from.
        scene_name: Scene.
        spec: The episode.
        scorer: ``scoring.scorer``.
        preset: ``sim.preset``; the base configuration's when None.

    Returns:
        ``base`` with the scene, peg, seed, scorer and preset set, on the simulated cell.
    """
    overrides: dict[str, Any] = {
        "sim.scene": scene_name,
        "sim.peg": spec.peg,
        "sim.seed": spec.seed,
        "scoring.scorer": scorer,
        "cell.kind": "sim",
    }
    if preset is not None:
        overrides["sim.preset"] = preset
    return with_overrides(base, overrides, source="eval e2e")


def true_grasp_yaw(ground_truth: dict[str, Any] | None, config: Config) -> float:
    """The peg's true yaw in the gripper, radians: the simulator's drawn grasp.

    Args:
        ground_truth: The episode's ground-truth summary.
        config: The episode's configuration (its nominal grasp, when the summary has none).

    Returns:
        The yaw.
    """
    errors = (ground_truth or {}).get("errors") or {}
    grasp = errors.get("grasp") or {}
    return math.radians(float(grasp.get("yaw_deg", config.sim.peg_grasp_yaw_deg)))


def run_one(config: Config, spec: EpisodeSpec, out_dir: Path) -> EpisodeSummary:
    """Runs and judges one episode.

    Args:
        config: The episode's configuration (see :func:`episode_config`).
        spec: The episode.
        out_dir: Folder for the episode's files.

    Returns:
        The judged episode.
    """
    from bt_insert.factory import build_cell
    from bt_insert.runner import run_episode

    wall0 = time.perf_counter()
    try:
        result = run_episode(config, out_dir, build_cell)
    except Exception as error:
        # One bad episode never ends the benchmark: it is recorded with its exception.
        cause = "safety" if isinstance(error, SafetyAbort | DeviceError) else "error"
        if isinstance(error, InputError):
            code = Outcome.BAD_INPUT
        else:
            code = Outcome.SAFETY_ABORT if cause == "safety" else Outcome.ERROR
        return EpisodeSummary(
            placement=spec.placement,
            seed=spec.seed,
            peg=spec.peg,
            outcome="safety_abort" if cause == "safety" else "error",
            success=False,
            first_attempt=False,
            attempts=[],
            first_cause=cause,
            final_cause=cause,
            clock_s=0.0,
            reason=f"{type(error).__name__}: {error}",
            exit_code=int(code),
            wall_s=time.perf_counter() - wall0,
        )
    scene = load_scene(config.sim.scene, seed=config.sim.seed)
    mates = scene.peg(spec.peg).mates
    grasp_yaw = true_grasp_yaw(result.ground_truth, config)
    truths = list((result.error_budget or {}).get("attempts") or [])
    truths += [None] * (len(result.attempts) - len(truths))
    tolerances = Tolerances.of(config)
    verdicts = [
        judge_attempt(a, scene, mates, grasp_yaw, truth, tolerances)
        for a, truth in zip(result.attempts, truths, strict=False)
    ]
    outcome = result.outcome.label
    truth = (result.ground_truth or {}).get("inserted_hole", mates[0] if mates else None)
    verdicts, success = confirm_insertion(verdicts, outcome, truth, mates)
    first = success and verdicts[0].cause is None
    stopped = outcome in ("error", "bad_input", "interrupted")
    if first:
        first_cause = None
    elif verdicts:
        first_cause = verdicts[0].cause
    else:
        first_cause = "error" if stopped else "detection"
    return EpisodeSummary(
        placement=spec.placement,
        seed=spec.seed,
        peg=spec.peg,
        outcome=outcome,
        success=success,
        first_attempt=first,
        attempts=verdicts,
        first_cause=first_cause,
        final_cause=None if success else final_cause(verdicts, outcome, mates),
        clock_s=round(result.clock_s, 4),
        reason=result.reason,
        exit_code=int(result.outcome),
        error_budget=result.error_budget,
        phase_clock_s=phase_times(result.phases),
        corrections_samples=int(((result.corrections or {}).get("used") or {}).get("samples", 0)),
        wall_s=time.perf_counter() - wall0,
    )


def phase_name(behaviour: str) -> str:
    """A behaviour's phase: its name without the hole and yaw numbers.

    Args:
        behaviour: Behaviour name (``Spiral 1 2``, ``Touch Plate 1``).

    Returns:
        The phase (``Spiral``, ``Touch Plate``).
    """
    words = behaviour.split()
    while words and words[-1].isdigit():
        words.pop()
    return " ".join(words) or behaviour


def phase_times(phases: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Cell time per phase of an episode.

    Args:
        phases: The runner's phase spans (``behaviour``, ``clock_s``).

    Returns:
        Phase to total cell time, s.
    """
    totals: dict[str, float] = {}
    for span in phases:
        name = phase_name(str(span.get("behaviour", "")))
        totals[name] = round(totals.get(name, 0.0) + float(span.get("clock_s", 0.0)), 4)
    return totals


def _spread(values: Sequence[float]) -> dict[str, Any]:
    if not values:
        return {"n": 0, "median": None, "p95": None}
    array = np.asarray(values, dtype=float)
    return {
        "n": len(values),
        "median": round(float(np.median(array)), 4),
        "p95": round(float(np.percentile(array, 95)), 4),
    }


def closed_loop_statistics(episodes: Sequence[EpisodeSummary]) -> dict[str, Any]:
    """What the closed loop did: phase times, re-localised retries, the aim's error.

    Args:
        episodes: Judged episodes.

    Returns:
        ``phase_clock_s`` (median and p95 per phase over the timed episodes),
        ``relocalised_retries`` (attempts at a hole an earlier attempt of the episode
        tried, and how many inserted), ``final_attempt_offset_mm`` and
        ``first_attempt_offset_mm`` (the peg's true offset from the hole at the approach)
        and the same first-attempt offset split by whether corrections were in use.
    """
    timed = [e for e in episodes if e.phase_clock_s]
    names = sorted({name for e in timed for name in e.phase_clock_s})
    phases = {name: _spread([e.phase_clock_s.get(name, 0.0) for e in timed]) for name in names}
    retries = inserted = 0
    for episode in episodes:
        seen: set[str | None] = set()
        for attempt in episode.attempts:
            if attempt.hole is not None and attempt.hole in seen:
                retries += 1
                inserted += attempt.cause is None and attempt.outcome == "inserted"
            seen.add(attempt.hole)

    def offsets(chosen: Sequence[EpisodeSummary], index: int) -> list[float]:
        found = (e.attempts[index].insertion_offset_mm for e in chosen if e.attempts)
        return [float(offset) for offset in found if offset is not None]

    corrected = [e for e in episodes if e.corrections_samples > 0]
    uncorrected = [e for e in episodes if e.corrections_samples == 0]
    return {
        "phase_clock_s": phases,
        "relocalised_retries": {"attempts": retries, "inserted": inserted},
        "final_attempt_offset_mm": _spread(offsets(episodes, -1)),
        "first_attempt_offset_mm": _spread(offsets(episodes, 0)),
        "first_attempt_offset_by_corrections_mm": {
            "without": _spread(offsets(uncorrected, 0)),
            "with": _spread(offsets(corrected, 0)),
        },
    }


def episode_job(
    config: Config,
    spec: EpisodeSpec,
    folder: Path,
    root: Path,
    group: int | None = None,
    sequential: bool = False,
) -> EpisodeJob:
    """The backend job of one episode.

    Args:
        config: The episode's configuration (see :func:`episode_config`).
        spec: The episode.
        folder: Where the episode's files go (absolute).
        root: The run's output folder, which holds ``folder``.
        group: Jobs of one group run on one worker in order; the placement when None.
        sequential: The group's episodes run on one cell one after the other: each starts
            from the corrections the earlier ones verified (``cell.corrections``).

    Returns:
        The job, plain data: the configuration as JSON, the spec as the payload.
    """
    return EpisodeJob(
        index=spec.index,
        key=folder.relative_to(root).as_posix(),
        config=config.model_dump(mode="json"),
        seed=spec.seed,
        group=spec.placement if group is None else group,
        destination=str(folder),
        payload={"placement": spec.placement, "peg": spec.peg, "sequential": sequential},
    )


def run_episode_jobs(
    episodes: Sequence[tuple[Config, EpisodeSpec, Path]],
    backend: Backend | int,
    record: Callable[[int, EpisodeSummary], None],
    bar: tqdm[Any] | None = None,
    stop: Callable[[], bool] = lambda: False,
    sequential: bool = False,
) -> Outcome | None:
    """Runs and judges episodes on a backend; every evaluation that runs episodes does so here.

    A placement's episodes that share a folder of episodes run on one worker, in order.
    Each episode's files are written to its folder as it finishes, then ``record`` is
    called; an episode whose worker died twice is recorded as an ``infrastructure``
    failure, one whose judging raised as an ``error``.

    Args:
        episodes: Configuration, spec and files folder (absolute) of each episode; the
            folders are distinct.
        backend: Where they run; a number of local worker processes (1: this process).
        record: Called with ``(spec.index, summary)`` as each episode is judged.
        bar: Progress bar advanced per episode (its postfix names the last one done).
        stop: Asked after each episode: True starts no more.
        sequential: A placement's episodes run as one cell's runs in a row, each handing
            its corrections file to the next (see :func:`episode_job`).

    Returns:
        ``INTERRUPTED`` or ``TERMINATED`` when a signal stopped a backend whose episodes run
        elsewhere (see :meth:`Backend.run`), else None.
    """
    if not episodes:
        return None
    runner = LocalBackend(backend) if isinstance(backend, int) else backend
    folders = [folder.absolute() for _, _, folder in episodes]
    root = Path(os.path.commonpath([folder.parent for folder in folders]))
    groups: dict[tuple[Path, int], int] = {}
    jobs = [
        episode_job(
            config,
            spec,
            folder,
            root,
            groups.setdefault((folder.parent, spec.placement), len(groups)),
            sequential,
        )
        for (config, spec, _), folder in zip(episodes, folders, strict=True)
    ]

    tally = {"inserted": 0, "judged": 0}

    def done(job: EpisodeJob, summary: EpisodeSummary) -> None:
        record(job.index, summary)
        tally["judged"] += 1
        tally["inserted"] += summary.outcome == "inserted"
        if bar is not None:
            bar.set_postfix_str(
                progress_note(job.key, tally["inserted"], tally["judged"], "inserted")
            )
            bar.update(1)

    def lost(job: EpisodeJob, reason: str, infrastructure: bool) -> None:
        done(
            job,
            _lost_episode(job_spec(job), reason, "infrastructure" if infrastructure else "error"),
        )

    return runner.run(run_episode_job, jobs, root, done, lost, should_stop=stop)


def run_episode_job(job: EpisodeJob) -> EpisodeResult:
    """Runs and judges one episode job wherever the backend put it.

    The episode runs in a scratch folder; its files come back with the judged episode.

    Args:
        job: A job from :func:`episode_job`.

    Returns:
        The :class:`EpisodeSummary` and the episode's files.
    """
    from bt_insert.config import config_from_dict

    config = config_from_dict(job.config, "eval e2e")
    spec = job_spec(job)
    if not job.payload.get("sequential"):
        return run_in_scratch(job, lambda folder: run_one(config, spec, folder))
    carried: dict[str, bytes] = {}

    def on_one_cell(folder: Path) -> EpisodeSummary:
        # The cell's corrections file, as the group's previous episode left it.
        path = folder.parent / CORRECTIONS_FILE
        if job.carry is not None:
            path.write_text(str(job.carry["corrections"]))
        chained = with_overrides(config, {"cell.corrections.file": str(path)}, "eval e2e")
        summary = run_one(chained, spec, folder)
        if path.is_file():
            carried[CORRECTIONS_FILE] = path.read_bytes()
        return summary

    result = run_in_scratch(job, on_one_cell)
    if CORRECTIONS_FILE in carried:
        result.files[CORRECTIONS_FILE] = carried[CORRECTIONS_FILE]
        result.carry = {"corrections": carried[CORRECTIONS_FILE].decode()}
    return result


def job_spec(job: EpisodeJob) -> EpisodeSpec:
    """The episode spec a job from :func:`episode_job` carries.

    Args:
        job: The job.

    Returns:
        The spec.
    """
    return EpisodeSpec(job.index, int(job.payload["placement"]), job.seed, str(job.payload["peg"]))


def summarise(episodes: Sequence[EpisodeSummary]) -> dict[str, Any]:
    """The benchmark's numbers from judged episodes.

    Args:
        episodes: Judged episodes.

    Returns:
        Counts, rates, per-connector counts, failure breakdowns and mean simulated times.
    """
    n = len(episodes)
    first = sum(e.first_attempt for e in episodes)
    retries = sum(e.success for e in episodes)
    per_connector: dict[str, dict[str, Any]] = {}
    for e in episodes:
        entry = per_connector.setdefault(
            e.peg, {"episodes": 0, "first_attempt": 0, "with_retries": 0, "failures": Counter()}
        )
        entry["episodes"] += 1
        entry["first_attempt"] += e.first_attempt
        entry["with_retries"] += e.success
        if e.final_cause is not None:
            entry["failures"][e.final_cause] += 1
    for entry in per_connector.values():
        entry["failures"] = {
            cause: entry["failures"][cause] for cause in CAUSES if entry["failures"][cause]
        }
    first_causes = Counter(e.first_cause for e in episodes if e.first_cause is not None)
    final_causes = Counter(e.final_cause for e in episodes if e.final_cause is not None)
    attempt_causes = Counter(a.cause for e in episodes for a in e.attempts if a.cause is not None)
    inserted = [e.clock_s for e in episodes if e.success]
    timed = [e.clock_s for e in episodes if e.outcome not in ("error", "bad_input", "interrupted")]
    return {
        "error_budget": budget_statistics(episodes),
        "n_episodes": n,
        "first_attempt_success": first,
        "success_with_retries": retries,
        "first_attempt_rate": round(first / n, 4) if n else 0.0,
        "with_retries_rate": round(retries / n, 4) if n else 0.0,
        "per_connector": per_connector,
        "failure_breakdown": {
            "first_attempt": {c: first_causes[c] for c in CAUSES},
            "after_retries": {c: final_causes[c] for c in CAUSES},
            "failed_attempts": {c: attempt_causes[c] for c in CAUSES},
        },
        "mean_attempts": round(sum(len(e.attempts) for e in episodes) / n, 3) if n else 0.0,
        "mean_sim_time_s": round(sum(timed) / len(timed), 3) if timed else 0.0,
        "mean_sim_time_inserted_s": round(sum(inserted) / len(inserted), 3) if inserted else None,
        "closed_loop": closed_loop_statistics(episodes),
    }


def budget_samples(episodes: Sequence[EpisodeSummary]) -> dict[str, list[float]]:
    """Every numeric error-budget quantity with its values over the episodes.

    Args:
        episodes: Judged episodes.

    Returns:
        Quantity name to the values of the episodes that measured it, in the order the
        budgets name them.
    """
    samples: dict[str, list[float]] = {}
    for episode in episodes:
        for name, value in (episode.error_budget or {}).items():
            if name in ("hole", "attempts"):
                continue
            values = samples.setdefault(name, [])
            if isinstance(value, int | float) and math.isfinite(value):
                values.append(float(value))
    return samples


def budget_statistics(episodes: Sequence[EpisodeSummary]) -> dict[str, dict[str, Any]]:
    """Median, 95th percentile and maximum of every error-budget quantity.

    Args:
        episodes: Judged episodes.

    Returns:
        Quantity name to ``{n, median, p95, max}``; the statistics are None when no
        episode measured the quantity.
    """
    out: dict[str, dict[str, Any]] = {}
    for name, values in budget_samples(episodes).items():
        if not values:
            out[name] = {"n": 0, "median": None, "p95": None, "max": None}
            continue
        array = np.asarray(values)
        out[name] = {
            "n": len(values),
            "median": round(float(np.median(array)), 4),
            "p95": round(float(np.percentile(array, 95)), 4),
            "max": round(float(array.max()), 4),
        }
    return out


def format_report(results: dict[str, Any]) -> str:
    """Terminal summary of an end-to-end run.

    Args:
        results: The dictionary written to ``results.json``.

    Returns:
        A few lines: totals, one line per connector, failure causes.
    """
    n = results["n_episodes"]
    first, retries = results["first_attempt_success"], results["success_with_retries"]
    lines = [
        f"first attempt: {first}/{n} ({100 * results['first_attempt_rate']:.1f} %)",
        f"with retries:  {retries}/{n} ({100 * results['with_retries_rate']:.1f} %)",
    ]
    for name, entry in results["per_connector"].items():
        lines.append(
            f"  {name:<12} first {entry['first_attempt']}/{entry['episodes']}  "
            f"retries {entry['with_retries']}/{entry['episodes']}"
        )
    for series, counts in results["failure_breakdown"].items():
        listed = ", ".join(f"{cause} {count}" for cause, count in counts.items() if count) or "none"
        lines.append(f"failures ({series.replace('_', ' ')}): {listed}")
    budget = results.get("error_budget") or {}
    if budget:
        lines.append(f"error budget (median / p95 / max), preset {results.get('preset')}:")
    for name, stats in budget.items():
        if stats["n"]:
            lines.append(
                f"  {name:<26} {stats['median']:.3f} / {stats['p95']:.3f} / {stats['max']:.3f}"
                f"  (n={stats['n']})"
            )
        else:
            lines.append(f"  {name:<26} not measured")
    success_time = results.get("mean_sim_time_inserted_s")
    lines.append(
        f"mean cell time per episode: {results['mean_sim_time_s']:.2f} s, per success: "
        + ("-" if success_time is None else f"{success_time:.2f} s")
        + f"; wall {results['run']['wall_s']:.1f} s with {results['run']['workers']} worker(s)"
        f" on the {results['run'].get('backend', 'local')} backend"
    )
    lines.extend(_closed_loop_lines(results.get("closed_loop") or {}))
    return "\n".join(lines)


def _closed_loop_lines(loop: dict[str, Any]) -> list[str]:
    if not loop:
        return []

    def spread(stats: dict[str, Any]) -> str:
        if not stats.get("n"):
            return "not measured"
        return f"{stats['median']:.2f} / {stats['p95']:.2f}  (n={stats['n']})"

    retries = loop["relocalised_retries"]
    lines = [
        f"retries at a hole already tried: {retries['inserted']}/{retries['attempts']} inserted",
        "aim error, peg to hole at the approach (median / p95 mm):",
        f"  first attempt               {spread(loop['first_attempt_offset_mm'])}",
        f"  final attempt               {spread(loop['final_attempt_offset_mm'])}",
    ]
    split = loop["first_attempt_offset_by_corrections_mm"]
    if split["with"].get("n"):
        lines.append(f"  first, without corrections  {spread(split['without'])}")
        lines.append(f"  first, with corrections     {spread(split['with'])}")
    lines.append("cell time per phase (median / p95 s):")
    for name, stats in loop["phase_clock_s"].items():
        lines.append(f"  {name:<26}  {spread(stats)}")
    return lines


def run_e2e(
    out_dir: str | Path,
    *,
    scene: str = "nuc-backpanel",
    placements: int = 12,
    seed: int = 0,
    scorer: str = "default",
    workers: int = 1,
    pegs: Sequence[str] | None = None,
    base: Config | None = None,
    preset: str | None = None,
    progress: bool = True,
    backend: Backend | None = None,
    sequential: bool = False,
) -> tuple[dict[str, Any], dict[str, Path]]:
    """The ``bt-insert eval e2e`` command: run every episode, judge, write results and figures.

    Episodes are seeded, so the results depend neither on ``workers`` nor on the backend.
    They are independent by default; ``sequential`` runs a placement's pegs one after
    another on one cell (one calibration draw), each starting from the corrections the
    earlier ones verified.

    Args:
        out_dir: Output folder: ``results.json``, the figures, one sub-folder per episode.
        scene: Built-in scene or YAML file.
        placements: Number of random plate placements.
        seed: Run seed (placement seeds derive from it).
        scorer: ``default``, ``vlm`` or ``remote``.
        workers: Processes running episodes side by side (when ``backend`` is None).
        pegs: Pegs to hold; every hole of the scene when None.
        base: Configuration to start from; defaults when None.
        preset: ``sim.preset`` of every episode (``ideal``, ``realistic``, ``harsh``); the
            base configuration's (``realistic`` by default) when None.
        progress: Show a progress bar on stderr.
        backend: Where the episodes run (left open); a local pool of ``workers`` when None.
        sequential: Run each placement's pegs in a row on one cell, learning corrections.

    Returns:
        The results dictionary and the files written by role.

    Raises:
        InputError: For a bad scene, peg, count, scorer or preset.
    """
    from bt_insert.eval.figures import (
        plot_error_budget,
        plot_failure_breakdown,
        plot_success_by_connector,
    )

    if scorer not in SCORERS:
        raise InputError(f"--scorer: unknown scorer {scorer!r}, expected {', '.join(SCORERS)}")
    if preset is not None and preset not in SIM_PRESETS:
        raise InputError(f"--preset: unknown preset {preset!r}, expected {', '.join(SIM_PRESETS)}")
    backend = backend or LocalBackend(workers)
    base = base or Config()
    out = prepare_dir(Path(out_dir), role="--out")
    specs = episode_specs(scene, placements, seed, pegs)
    configs = [episode_config(base, scene, spec, scorer, preset) for spec in specs]
    folders = [out / "episodes" / spec.folder for spec in specs]
    wall0 = time.perf_counter()
    episodes: list[EpisodeSummary | None] = [None] * len(specs)
    header = {
        "scene": scene,
        "placements": placements,
        "seed": seed,
        "scorer": scorer,
        "preset": configs[0].sim.preset,
        "noise": noise_profile(configs[0].sim).name,
        "mode": "sequential" if sequential else "independent",
    }
    run = backend.describe()
    files: dict[str, Path] = {"results": out / "results.json"}
    stopped: str | None = None

    def record(index: int, summary: EpisodeSummary) -> None:
        nonlocal stopped
        episodes[index] = summary
        if summary.outcome == "interrupted" and stopped is None:
            stopped = Outcome(summary.exit_code).stop_signal
        _write_results(files["results"], header, episodes, run, wall0, stopped)

    with (
        OutputLock(out),
        progress_bar(len(specs), "e2e", progress) as bar,
    ):
        signalled = run_episode_jobs(
            list(zip(configs, specs, folders, strict=True)),
            backend,
            record,
            bar,
            lambda: stopped is not None,
            sequential,
        )
        if signalled is not None and stopped is None:
            stopped = signalled.stop_signal
        results = _write_results(files["results"], header, episodes, run, wall0, stopped)
    per = results["per_connector"]
    files["success_by_connector"] = plot_success_by_connector(
        {k: v["first_attempt"] for k, v in per.items()},
        {k: v["with_retries"] for k, v in per.items()},
        {k: v["episodes"] for k, v in per.items()},
        out / "success_by_connector.png",
    )
    judged = [e for e in episodes if e is not None]
    files["error_budget"] = plot_error_budget(budget_samples(judged), out / "error_budget.png")
    breakdown = results["failure_breakdown"]
    files["failure_breakdown"] = plot_failure_breakdown(
        {"first attempt": breakdown["first_attempt"], "after retries": breakdown["after_retries"]},
        CAUSES,
        out / "failure_breakdown.png",
    )
    return results, files


def _write_results(
    path: Path,
    header: dict[str, Any],
    episodes: Sequence[EpisodeSummary | None],
    run: dict[str, Any],
    wall0: float,
    stopped: str | None,
) -> dict[str, Any]:
    """Writes ``results.json`` from the episodes judged so far (atomically)."""
    judged = [e for e in episodes if e is not None]
    results = {
        **header,
        "complete": len(judged) == len(episodes),
        "episodes_done": len(judged),
        "episodes_planned": len(episodes),
        "stopped": stopped,
        **summarise(judged),
        "episodes": [e.to_dict() for e in judged],
        "run": {**run, "wall_s": round(time.perf_counter() - wall0, 2)},
    }
    write_text(path, json.dumps(results, indent=2))
    return results


def _lost_episode(spec: EpisodeSpec, reason: str, cause: str) -> EpisodeSummary:
    """The record of an episode that produced no summary of its own."""
    return EpisodeSummary(
        placement=spec.placement,
        seed=spec.seed,
        peg=spec.peg,
        outcome="error",
        success=False,
        first_attempt=False,
        attempts=[],
        first_cause=cause,
        final_cause=cause,
        clock_s=0.0,
        reason=reason,
        exit_code=int(Outcome.ERROR),
    )
