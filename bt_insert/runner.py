"""Runs one insertion episode: builds the cell and services, ticks the tree, writes files.

In lockstep simulation every iteration ticks the tree, waits for the worker, then runs
``cycles_per_tick`` control cycles; on a real cell the control loop runs in its own
thread and the tree ticks at ``tree.tick_period_s`` of wall time.
"""

from __future__ import annotations

import contextlib
import json
import logging
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, cast

import py_trees
from py_trees.common import Status

from bt_insert import blackboard
from bt_insert.behaviours.beliefs import corrected_beliefs, record_correction
from bt_insert.behaviours.context import Context
from bt_insert.cell import Cell, GroundTruth
from bt_insert.config import Config
from bt_insert.errors import (
    BtInsertError,
    ConfigError,
    DeviceError,
    InputError,
    Outcome,
    SafetyAbort,
)
from bt_insert.interrupts import StopRequests
from bt_insert.output_dir import (
    OutputLock,
    clear_earlier_run,
    prepare_dir,
    sub_dir,
    write_text,
)
from bt_insert.records import AttemptRecord, BehaviourError, EpisodeBelief, InHandEstimate
from bt_insert.scoring.recording import RecordingScorer
from bt_insert.status import TickLog, render_snapshot, snapshot
from bt_insert.status.overview import annotate_overview, write_rgb_png
from bt_insert.tare import TareRecord
from bt_insert.worker import Worker

_log = logging.getLogger(__name__)


@dataclass
class PhaseTimer:
    """Clock and wall time each behaviour spent between its first RUNNING and its end."""

    clock_now: Callable[[], float]
    started: dict[str, tuple[float, float]] = field(default_factory=dict)
    spans: list[dict[str, Any]] = field(default_factory=list)
    _last: dict[str, Status] = field(default_factory=dict)
    _leaves: list[py_trees.behaviour.Behaviour] | None = None

    def record(self, tree: py_trees.trees.BehaviourTree) -> None:
        """Post-tick handler: notes status transitions of leaf behaviours.

        The leaves are listed once: the insertion trees do not change shape while they run.
        """
        if self._leaves is None:
            self._leaves = [node for node in tree.root.iterate() if not node.children]
        for node in self._leaves:
            previous = self._last.get(node.name, Status.INVALID)
            if node.status == previous:
                continue
            self._last[node.name] = node.status
            if node.status == Status.RUNNING or (
                previous == Status.INVALID and node.status != Status.INVALID
            ):
                self.started.setdefault(node.name, (self.clock_now(), time.perf_counter()))
            if node.status in (Status.SUCCESS, Status.FAILURE) and node.name in self.started:
                clock0, wall0 = self.started.pop(node.name)
                self.spans.append(
                    {
                        "behaviour": node.name,
                        "status": node.status.value,
                        "clock_s": round(self.clock_now() - clock0, 4),
                        "wall_s": round(time.perf_counter() - wall0, 4),
                    }
                )


@dataclass
class EpisodeResult:
    """What one episode did.

    Attributes:
        outcome: Inserted, not inserted or safety abort.
        reason: One line explaining the outcome.
        attempts: Every attempt in order.
        chosen_hole: Candidate index of the hole the peg went into, if any.
        ticks: Number of ticks.
        clock_s: Episode duration on the cell's clock (virtual in simulation).
        wall_s: Wall-clock duration.
        files: Written files by role.
        phases: Time spent per behaviour.
        ground_truth: Simulator truth (hole names), None on a real cell.
        behaviour_errors: Exceptions that ended behaviours in FAILURE, in order.
        error: Traceback of the exception behind the outcome, if one was.
        warnings: Problems that did not change the outcome (a render that failed).
        error_budget: What the executive believed against the simulator's truth
            (:meth:`bt_insert.cell.GroundTruth.error_budget`), None on a real cell.
        tares: The force-torque sensor's tares: when, what each removed, the residual.
        corrections: The cell's corrections: the file, what they said at the start, the
            sample this run added (None without ``cell.corrections.file``).
    """

    outcome: Outcome
    reason: str
    attempts: list[AttemptRecord]
    chosen_hole: int | None
    ticks: int
    clock_s: float
    wall_s: float
    files: dict[str, Path] = field(default_factory=dict)
    phases: list[dict[str, Any]] = field(default_factory=list)
    ground_truth: dict[str, Any] | None = None
    behaviour_errors: list[BehaviourError] = field(default_factory=list)
    error: str | None = None
    warnings: list[str] = field(default_factory=list)
    error_budget: dict[str, Any] | None = None
    tares: list[TareRecord] = field(default_factory=list)
    corrections: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {
            "outcome": self.outcome.label,
            "exit_code": int(self.outcome),
            "reason": self.reason,
            "chosen_hole": self.chosen_hole,
            "attempts": [a.to_dict() for a in self.attempts],
            "behaviour_errors": [e.to_dict() for e in self.behaviour_errors],
            "ticks": self.ticks,
            "clock_s": round(self.clock_s, 4),
            "wall_s": round(self.wall_s, 3),
            "phases": self.phases,
            "files": {k: str(v) for k, v in self.files.items()},
            "ground_truth": self.ground_truth,
            "error": self.error,
            "warnings": self.warnings,
            "error_budget": self.error_budget,
            "tares": [t.to_dict() for t in self.tares],
            "corrections": self.corrections,
        }


def _failure_reason(root: py_trees.behaviour.Behaviour, attempts: list[AttemptRecord]) -> str:
    fault = blackboard.read_value("safety_fault")
    if fault:
        return f"safety abort: {fault}"
    if attempts:
        tried = "; ".join(
            f"hole {a.hole_index} yaw {a.yaw_rank + 1}: {a.outcome} ({a.reason})" for a in attempts
        )
        return f"not inserted after {len(attempts)} attempts: {tried}"
    failed = [n for n in root.iterate() if n.status == Status.FAILURE and not n.children]
    if failed:
        return f"{failed[-1].name} failed: {failed[-1].feedback_message}"
    return "tree did not finish"


def build_services(config: Config, cell: Cell) -> Context:
    """Builds the control loop, scorer, segmenter and worker for ``cell``.

    Args:
        config: Full configuration.
        cell: The cell.

    Returns:
        The context to set the tree up with.
    """
    from bt_insert.motion.control_loop import ControlLoop
    from bt_insert.perception.segmentation import build_segmenter
    from bt_insert.scoring.factory import build_scorer

    loop = cell.control_loop if cell.control_loop is not None else ControlLoop(cell, config)
    faults = cell.service_faults
    scorer = build_scorer(config.scoring)
    return Context(
        config=config,
        cell=cell,
        beliefs=corrected_beliefs(config),
        loop=loop,
        scorer=scorer if faults is None else faults.wrap_scorer(scorer),
        segmenter=build_segmenter(config.detection),
        worker=Worker(
            config.tree.worker_threads, wrap_job=None if faults is None else faults.wrap_job
        ),
    )


def build_context(config: Config, build_cell: Callable[[Config], Cell]) -> Context:
    """Builds the cell and its services; the cell is closed again if the services fail.

    Args:
        config: Full configuration.
        build_cell: Makes the cell, e.g. :func:`bt_insert.factory.build_cell`.

    Returns:
        The context; the control loop is not started yet.
    """
    cell = build_cell(config)
    try:
        return build_services(config, cell)
    except BaseException:
        cell.close()
        raise


@dataclass
class RunningEpisode:
    """What a :class:`RunObserver` sees of a running episode.

    Attributes:
        tree: The ticking tree.
        context: Its run-time services.
        log: The tick log (``log.subscribe`` streams its lines).
        out_dir: The output folder.
    """

    tree: py_trees.trees.BehaviourTree
    context: Context
    log: TickLog
    out_dir: Path


class RunObserver(Protocol):
    """A hook into an episode: live viewer, recorder, progress display.

    ``started`` runs before the tree is set up, ``ticked`` after every tick, ``finished``
    once the episode's files are written (also when the episode raised; ``result`` is
    then None). An observer's exception is logged and never ends the episode.
    """

    def started(self, episode: RunningEpisode) -> None:
        """The tree is built and logged, not yet set up."""

    def ticked(self, episode: RunningEpisode) -> None:
        """One tick ran."""

    def finished(self, episode: RunningEpisode, result: EpisodeResult | None) -> None:
        """Every file is written; the robot is stopped."""


def _notify(observers: Sequence[RunObserver], hook: str, *args: Any) -> None:
    for observer in observers:
        try:
            getattr(observer, hook)(*args)
        except Exception:
            _log.exception("%s.%s failed", type(observer).__name__, hook)


def write_overview(out_dir: Path) -> Path | None:
    """Writes ``overview.png``: the overview annotated with holes, ranks, yaws and attempts.

    Args:
        out_dir: The episode folder.

    Returns:
        The file, or None when the run never captured an overview.
    """
    frame = blackboard.read_value("overview")
    if frame is None:
        return None
    image = annotate_overview(
        cast(Any, frame),
        cast(list[Any], blackboard.read_value("candidates") or []),
        answers=cast(list[Any], blackboard.read_value("hole_answers") or []),
        ranking=cast(list[int], blackboard.read_value("hole_ranking") or []),
        yaw_hypotheses=cast(dict[int, Any], blackboard.read_value("yaw_hypotheses") or {}),
        attempts=cast(list[AttemptRecord], blackboard.read_value("attempts") or []),
    )
    path = out_dir / "overview.png"
    write_rgb_png(path, image)
    return path


def _ground_truth(
    cell: Cell, attempts: list[AttemptRecord]
) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """The simulator's truth and the episode's error budget; Nones on a real cell."""
    truth = cell.ground_truth
    if truth is None:
        return None, None
    summary: Callable[[], dict[str, Any]] | None = getattr(truth, "summary", None)
    facts = summary() if summary is not None else None
    if not isinstance(truth, GroundTruth):
        return facts, None
    candidates = cast(list[Any], blackboard.read_value("candidates") or [])
    belief = EpisodeBelief(
        attempts=tuple(attempts),
        hole_centres=tuple(
            (float(c.centroid_world[0]), float(c.centroid_world[1]), float(c.centroid_world[2]))
            for c in candidates
        ),
        in_hand=cast(InHandEstimate | None, blackboard.read_value("in_hand")),
    )
    return facts, truth.error_budget(belief)


_SUB_FOLDERS = ("views", "snapshots")
"""Sub-folders a run writes into; a symbolic link under one of these names is refused."""
_RUN_FILES = (
    "ticks.jsonl",
    "summary.json",
    "overview.png",
    "tree.dot",
    "tree.txt",
    "tree.svg",
    "tree.png",
)
"""Files a run writes into its folder."""


def _claim_output(out_dir: Path) -> tuple[Path, OutputLock]:
    """Creates ``out_dir``, clears an earlier run's files and locks it for one run.

    Raises:
        InputError: When one of these fails.
    """
    folder = prepare_dir(Path(out_dir), role="--out")
    for name in _SUB_FOLDERS:
        if (folder / name).is_symlink():
            raise InputError(f"{folder / name}: is a symbolic link; refusing to write through it")
    lock = OutputLock(folder)
    lock.acquire()
    try:
        clear_earlier_run(lock, _RUN_FILES, _SUB_FOLDERS)
    except BaseException:
        lock.release()
        raise
    return folder, lock


def _close_services(context: Context) -> list[tuple[str, Exception]]:
    """Stops the worker, brakes and closes the loop, stops the robot, closes the cell.

    Each step runs even when an earlier one fails; the failures are returned.
    """
    failures: list[tuple[str, Exception]] = []
    loop_closed = False
    for step, action in (
        ("worker", context.worker.close),
        ("control loop", context.loop.close),
        ("robot stop", context.cell.robot.stop),
        ("cell", context.cell.close),
    ):
        if step == "robot stop" and loop_closed:
            continue  # the loop stopped the robot itself
        try:
            action()
        except Exception as error:
            failures.append((step, error))
        else:
            loop_closed = loop_closed or step == "control loop"
    return failures


def _traceback(error: BaseException) -> str:
    return "".join(traceback.format_exception(error)).rstrip()


def _describe(error: BaseException) -> str:
    text = str(error)
    return text if isinstance(error, BtInsertError) else f"{type(error).__name__}: {text}"


def _error_outcome(error: BaseException, where: str) -> tuple[Outcome, str]:
    if isinstance(error, InputError):
        return Outcome.BAD_INPUT, f"bad input {where}: {_describe(error)}"
    if isinstance(error, DeviceError | SafetyAbort):
        return Outcome.SAFETY_ABORT, f"device fault {where}: {_describe(error)}"
    return Outcome.ERROR, f"internal error {where}: {_describe(error)}"


@dataclass
class _Ending:
    """Everything that decides an episode's outcome, gathered once the tree stopped."""

    root_status: Status
    inserted: bool
    attempts: list[AttemptRecord]
    error: BaseException | None
    stop: Outcome | None
    loop_fault: str | None
    behaviour_errors: list[BehaviourError]
    cleanup: list[tuple[str, Exception]]


def _decide_outcome(
    ending: _Ending, root: py_trees.behaviour.Behaviour
) -> tuple[Outcome, str, BaseException | None]:
    """The episode's outcome, its reason and the exception to report, most severe first.

    Exit 0 needs the tree to succeed with the peg verified inserted and no fault of any
    kind anywhere in the episode: a device that failed after the last motion still fails
    the run. An exception a behaviour turned into its FAILURE is an honest failure of that
    behaviour (listed in ``behaviour_errors``) unless it came from a device or a service.
    """
    done = ending.root_status == Status.SUCCESS and ending.inserted
    if ending.stop is not None and not done:
        name = ending.stop.stop_signal
        return ending.stop, f"interrupted by {name}; robot braked to rest", None
    if ending.error is not None:
        outcome, reason = _error_outcome(ending.error, "while running the tree")
        return outcome, reason, ending.error
    faults = [ending.loop_fault] if ending.loop_fault else []
    board_fault = blackboard.read_value("safety_fault")
    if board_fault and not faults:
        faults.append(str(board_fault))
    faults += [
        f"device fault in {e.behaviour}: {e.message}"
        for e in ending.behaviour_errors
        if e.device_fault
    ]
    faults += [
        f"closing the {step}: {_describe(e)}"
        for step, e in ending.cleanup
        if isinstance(e, DeviceError | SafetyAbort)
    ]
    if faults or any(a.outcome == "safety" for a in ending.attempts):
        reason = faults[0] if faults else _failure_reason(root, ending.attempts)
        if not reason.startswith(("safety abort", "device fault")):
            reason = f"safety abort: {reason}"
        return Outcome.SAFETY_ABORT, reason, None
    for step, error in ending.cleanup:
        outcome, reason = _error_outcome(error, f"closing the {step}")
        return outcome, reason, error
    if done:
        return Outcome.INSERTED, "peg inserted", None
    if ending.root_status == Status.SUCCESS:
        return Outcome.NOT_INSERTED, "dry run finished", None
    return Outcome.NOT_INSERTED, _failure_reason(root, ending.attempts), None


def run_tree(
    root: py_trees.behaviour.Behaviour,
    context: Context,
    out_dir: Path,
    *,
    render_every: int = 0,
    render_visited_only: bool = False,
    on_tick: Callable[[int], None] | None = None,
    observers: Sequence[RunObserver] = (),
) -> EpisodeResult:
    """Sets up and ticks ``root`` until it finishes; always leaves the robot stopped.

    Every path out of the run (success, failure, a fault, an exception in the tree or in
    ``on_tick``, SIGINT, SIGTERM or SIGHUP) stops the tree, brakes the robot to rest, closes the
    cell and writes ``ticks.jsonl``, ``tree.*`` and ``summary.json``; the outcome and its
    reason say what happened. Exceptions are reported in the result, not raised, except
    ``KeyboardInterrupt`` and ``SystemExit`` from outside the signal handlers, which are
    raised again once the files are written.

    Args:
        root: Tree root.
        context: Run-time services.
        out_dir: Folder for ``ticks.jsonl``, ``tree.*``, ``overview.png``, ``views/`` and
            ``summary.json``; locked for the run.
        render_every: Also render a snapshot every this many ticks (0: final only).
        render_visited_only: Draw only the visited branches in ``tree.dot/.svg/.png`` and
            the periodic renders (see :func:`bt_insert.status.render.dot_graph`).
        on_tick: Called after every tick with the tick count (tests inject faults here).
        observers: Hooks told of the start, every tick and the end (see
            :class:`RunObserver`).

    Returns:
        The episode result.

    Raises:
        InputError: If ``out_dir`` cannot be written or another run holds it (the cell is
            closed before), or ``summary.json`` cannot be written.
    """
    try:
        folder, lock = _claim_output(out_dir)
    except BaseException:
        _close_services(context)
        raise
    try:
        return _run_claimed(
            root,
            context,
            folder,
            (render_every, render_visited_only),
            on_tick,
            observers,
            StopRequests(),
        )
    finally:
        lock.release()


def _run_claimed(
    root: py_trees.behaviour.Behaviour,
    context: Context,
    out_dir: Path,
    renders: tuple[int, bool],
    on_tick: Callable[[int], None] | None,
    observers: Sequence[RunObserver],
    stops: StopRequests,
) -> EpisodeResult:
    config, cell, loop = context.config, context.cell, context.loop
    render_every, visited_only = renders
    tree = py_trees.trees.BehaviourTree(root)
    keys = [spec.path for spec in blackboard.KEYS.values()]
    try:
        log = TickLog(
            out_dir / "ticks.jsonl",
            cell.clock.now,
            keys,
            keyframe_every=config.tree.log_keyframe_every,
        )
    except BaseException:
        _close_services(context)
        raise
    timer = PhaseTimer(cell.clock.now)
    tree.add_post_tick_handler(timer.record)
    log.attach(tree)
    context.scorer = RecordingScorer(context.scorer, out_dir / "views")
    episode = RunningEpisode(tree=tree, context=context, log=log, out_dir=out_dir)
    wall0, clock0 = time.perf_counter(), cell.clock.now()
    files: dict[str, Path] = {"log": log.path}
    warnings: list[str] = []
    error: BaseException | None = None
    result: EpisodeResult | None = None
    with stops:
        _notify(observers, "started", episode)
        try:
            tree.setup(context=context)
            loop.start()
            cycles = config.cycles_per_tick
            while (
                root.status not in (Status.SUCCESS, Status.FAILURE)
                and tree.count < config.tree.max_ticks
                and not stops.requested
            ):
                tree.tick()
                if on_tick is not None:
                    on_tick(tree.count)
                _notify(observers, "ticked", episode)
                if render_every and tree.count % render_every == 0:
                    render_every = _render_periodic(
                        log, out_dir, tree.count, (render_every, visited_only), warnings
                    )
                if root.status in (Status.SUCCESS, Status.FAILURE):
                    break
                if cell.lockstep:
                    context.worker.drain()
                    loop.step(cycles)
                else:
                    time.sleep(config.tree.tick_period_s)
        except BaseException as raised:
            # Everything below still runs, so the files of a crashed episode are complete.
            error = raised
        try:
            result = _finish(
                root,
                tree,
                context,
                log,
                timer,
                out_dir,
                visited_only,
                files,
                warnings,
                wall0,
                clock0,
                error,
                stops,
            )
        finally:
            _notify(observers, "finished", episode, result)
    if error is not None and not isinstance(error, Exception):
        raise error
    return result


def _finish(
    root: py_trees.behaviour.Behaviour,
    tree: py_trees.trees.BehaviourTree,
    context: Context,
    log: TickLog,
    timer: PhaseTimer,
    out_dir: Path,
    visited_only: bool,
    files: dict[str, Path],
    warnings: list[str],
    wall0: float,
    clock0: float,
    error: BaseException | None,
    stops: StopRequests,
) -> EpisodeResult:
    """Stops the tree and the cell, then writes the last log line, the renders, the
    overview and the summary; each step runs even when an earlier one fails."""
    config, cell, loop = context.config, context.cell, context.loop
    # The last line and the render show the tree as it was, before stopping it resets
    # every node to INVALID.
    try:
        log.write(tree, force=True)
    except Exception as problem:
        warnings.append(f"final log line not written: {_describe(problem)}")
    final = log.last or snapshot(root, tick=tree.count, time_s=cell.clock.now())
    cleanup: list[tuple[str, Exception]] = []
    if root.status == Status.RUNNING:
        try:
            root.stop(Status.INVALID)
        except Exception as problem:
            cleanup.append(("tree", problem))
    cleanup += _close_services(context)
    try:
        log.close()
    except Exception as problem:
        warnings.append(f"tick log not closed: {_describe(problem)}")
    try:
        rendered = render_snapshot(final, out_dir, stem="tree", visited_only=visited_only)
        for role, path in rendered.items():
            files[f"tree_{role}"] = path
    except Exception as problem:
        warnings.append(f"final render: {_describe(problem)}")
        for role in ("dot", "txt"):
            if (out_dir / f"tree.{role}").is_file():
                files[f"tree_{role}"] = out_dir / f"tree.{role}"
    try:
        overview = write_overview(out_dir)
    except Exception as problem:
        warnings.append(f"overview.png: {_describe(problem)}")
    else:
        if overview is not None:
            files["overview"] = overview
    if (out_dir / "views").is_dir():
        files["views"] = out_dir / "views"
    attempts = list(cast(list[AttemptRecord], blackboard.read_value("attempts") or []))
    event = loop.safety_fault
    ending = _Ending(
        root_status=root.status if error is None else Status.FAILURE,
        inserted=bool(blackboard.read_value("inserted")),
        attempts=attempts,
        error=error if isinstance(error, Exception) else None,
        stop=stops.outcome
        or (Outcome.INTERRUPTED if isinstance(error, KeyboardInterrupt) else None),
        loop_fault=None if event is None else f"{event.primitive}: {event.reason}",
        behaviour_errors=list(context.errors),
        cleanup=cleanup,
    )
    outcome, reason, reported = _decide_outcome(ending, root)
    if tree.count >= config.tree.max_ticks and outcome != Outcome.INSERTED:
        reason = f"stopped after tree.max_ticks={config.tree.max_ticks} ticks; {reason}"
    chosen = next((a.hole_index for a in attempts if a.outcome == "inserted"), None)
    try:
        truth, budget = _ground_truth(cell, attempts)
    except Exception as problem:  # evaluation data only: it never costs the summary
        truth, budget = None, None
        warnings.append(f"simulator ground truth unavailable: {type(problem).__name__}: {problem}")
    corrections = None
    if config.cell.corrections.file is not None:
        try:
            corrections = record_correction(
                config, context.hole_beliefs, attempts, outcome == Outcome.INSERTED
            )
        except Exception as problem:  # the run's outcome stands; the file is the loss
            warnings.append(f"corrections not recorded: {_describe(problem)}")
    result = EpisodeResult(
        outcome=outcome,
        reason=reason,
        attempts=attempts,
        chosen_hole=chosen,
        corrections=corrections,
        ticks=tree.count,
        clock_s=cell.clock.now() - clock0,
        wall_s=time.perf_counter() - wall0,
        files=files,
        phases=timer.spans,
        ground_truth=truth,
        error_budget=budget,
        behaviour_errors=list(context.errors),
        tares=list(context.tares),
        error=None if reported is None else _traceback(reported),
        warnings=warnings,
    )
    files["summary"] = write_text(out_dir / "summary.json", json.dumps(result.to_dict(), indent=2))
    return result


def _render_periodic(
    log: TickLog, out_dir: Path, tick: int, renders: tuple[int, bool], warnings: list[str]
) -> int:
    """Renders the last logged snapshot; returns the period, 0 once rendering failed."""
    period, visited_only = renders
    if log.last is None:
        return period
    try:
        render_snapshot(
            log.last,
            sub_dir(out_dir, "snapshots"),
            stem=f"tick_{tick:06d}",
            visited_only=visited_only,
        )
    except InputError as problem:
        warnings.append(f"snapshot renders stopped at tick {tick}: {problem}")
        return 0
    return period


def run_episode(
    config: Config,
    out_dir: Path,
    build_cell: Callable[[Config], Cell],
    *,
    tree: str | Callable[[Config], py_trees.behaviour.Behaviour] = "insertion",
    render_every: int = 0,
    render_visited_only: bool = False,
    on_tick: Callable[[int], None] | None = None,
    observers: Sequence[RunObserver] = (),
) -> EpisodeResult:
    """Builds everything from ``config`` and runs one episode.

    The output folder is checked and locked before the cell is built, so a bad
    ``--out`` or a second run on it fails before any device is touched; a cell or a
    service that cannot be built still leaves a ``summary.json`` with the reason.

    Args:
        config: Full configuration.
        out_dir: Output folder.
        build_cell: Makes the cell for ``config``: :func:`bt_insert.factory.build_cell`, or a
            prepared cell in tests (``lambda _: cell``).
        tree: ``insertion``, ``perception`` (dry run), or a tree factory
            (``create_root(config)``), called before the cell is built.
        render_every: Snapshot render period in ticks (0: final only).
        render_visited_only: Draw only the visited branches, see :func:`run_tree`.
        on_tick: Per-tick hook, see :func:`run_tree`.
        observers: Episode hooks, see :func:`run_tree`.

    Returns:
        The episode result.

    Raises:
        InputError: If the output folder cannot be used, the tree factory fails, or the
            cell or a service cannot be built from the configuration.
        DeviceError: If a device cannot be reached.
        ConfigError: For the insertion tree when neither ``insertion.seat.depth_mm`` nor the
            cell gives the held plug's insertion depth (seating could not be verified).
    """
    from bt_insert.trees import insertion, perception_only

    py_trees.blackboard.Blackboard.clear()
    built_in = {"insertion": insertion.create_root, "perception": perception_only.create_root}
    factory = built_in[tree] if isinstance(tree, str) else tree
    folder, lock = _claim_output(out_dir)
    # Signals during the set-up are noted too: the run then stops before its first tick.
    with StopRequests() as stops:
        try:
            try:
                root = factory(config)
            except BaseException as error:
                _write_failed_start(folder, error, "while building the tree")
                raise
            try:
                context = build_context(config, build_cell)
                if tree == "insertion":
                    _require_insertion_depth(config, context)
            except BaseException as error:
                _write_failed_start(folder, error)
                raise
            renders = (render_every, render_visited_only)
            return _run_claimed(root, context, folder, renders, on_tick, observers, stops)
        finally:
            lock.release()


def _require_insertion_depth(config: Config, context: Context) -> None:
    """Refuses to insert without the plug's insertion depth; closes the context then."""
    from bt_insert.behaviours.insertion import insertion_depth

    if insertion_depth(config, context.cell) is not None:
        return
    context.worker.close()
    context.loop.close()
    context.cell.close()
    raise ConfigError(
        "insertion.seat.depth_mm: not set, and the cell does not know the held plug's "
        "insertion depth; give the depth at which the plug is seated (mm)"
    )


def _write_failed_start(
    folder: Path, error: BaseException, where: str = "while building the cell"
) -> None:
    """``summary.json`` of a run whose tree, cell or services could not be built."""
    if isinstance(error, Exception):
        outcome, reason = _error_outcome(error, where)
    else:
        outcome, reason = Outcome.INTERRUPTED, f"interrupted {where}: {error!r}"
    result = EpisodeResult(
        outcome=outcome,
        reason=reason,
        attempts=[],
        chosen_hole=None,
        ticks=0,
        clock_s=0.0,
        wall_s=0.0,
        files={"summary": folder / "summary.json"},
        error=None if outcome != Outcome.ERROR else _traceback(error),
    )
    with contextlib.suppress(InputError):
        write_text(folder / "summary.json", json.dumps(result.to_dict(), indent=2))


def format_summary(result: EpisodeResult) -> str:
    """Human-readable summary for the terminal.

    Args:
        result: The episode result.

    Returns:
        A few lines: outcome, attempts, chosen hole, timings, files.
    """
    import math

    lines = [f"result: {result.outcome.label.replace('_', ' ')} ({result.reason})"]
    for number, attempt in enumerate(result.attempts, start=1):
        # hole_index counts detections, which need not follow the scene's hole list:
        # only the simulator's truth below may name a hole.
        lines.append(
            f"  attempt {number}: detected hole {attempt.hole_index}, yaw #{attempt.yaw_rank + 1} "
            f"{math.degrees(attempt.world_yaw):.1f} deg -> {attempt.outcome}"
            + (f": {attempt.reason}" if attempt.reason and attempt.outcome != "inserted" else "")
        )
    for error in result.behaviour_errors:
        lines.append(f"  error in {error.behaviour}: {error.exception}: {error.message}")
    if result.chosen_hole is not None:
        lines.append(f"chosen hole: detected hole {result.chosen_hole}")
    truth = result.ground_truth
    if truth is not None and "peg_hole" in truth:
        seated = truth.get("inserted_hole")
        lines.append(
            f"simulator truth: the peg mates with {truth['peg_hole']}; "
            + (f"it is inserted in {seated}" if seated else "it is in no hole")
        )
    lines.append(
        f"time: {result.clock_s:.2f} s on the cell clock, {result.wall_s:.2f} s wall, "
        f"{result.ticks} ticks"
    )
    lines += [f"warning: {warning}" for warning in result.warnings]
    for role in ("tree_svg", "tree_png", "tree_txt", "overview", "views", "log", "summary"):
        if role in result.files:
            lines.append(f"{role.replace('_', '.')}: {result.files[role]}")
    return "\n".join(lines)
