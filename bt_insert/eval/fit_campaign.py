"""Adversarial campaign of the insertion verdict: every peg against every opening.

Each trial puts a held peg over one opening of a scene, at one of four quarter-turn yaws of
that opening (the wrong holes and the flipped yaws a scorer may choose), with a position,
yaw and grasp-tilt error drawn within what the spiral leaves, and runs the attempt's
motion primitives against the simulator's contact model with a stiff robot: the guarded
descent, a short spiral if the peg did not drop in, the seat push (and the re-seats, as the
tree follows a push that stops short with them) and the lateral probe.
The executive's verdict (:func:`~bt_insert.motion.depth.is_seated` and
:func:`~bt_insert.motion.fit.judge_fit`, as Verify Inserted applies them) is then held
against the contact model's truth. A false success is a verdict of inserted for a peg that
is not seated in a mate; a false rejection is the reverse.

This isolates the verdict from perception and scoring, so that thousands of wrong-hole and
wrong-yaw attempts cost minutes rather than hours of whole episodes; ``eval e2e`` with the
surrogate scorer makes the same attempts inside whole episodes.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bt_insert.cell import Wrench
from bt_insert.config import Config, with_overrides
from bt_insert.errors import InputError
from bt_insert.geometry import tool_down_pose
from bt_insert.motion.depth import drop_below_contact, has_entered, is_seated, is_short
from bt_insert.motion.fit import judge_fit, mate_free_set, travel_limits
from bt_insert.motion.primitives import (
    GuardedDescend,
    Primitive,
    PrimitiveStatus,
    Reseat,
    SeatPush,
    SpiralSearch,
    Wiggle,
)
from bt_insert.motion.trajectory import MotionState
from bt_insert.output_dir import prepare_dir, write_text
from bt_insert.sim.cell import free_set_mm
from bt_insert.sim.contact import ContactModel
from bt_insert.sim.peg import PegSpec
from bt_insert.sim.scene import PlacedHole, Scene

CYCLE_S = 0.0035
"""Control cycle of the trials (a MELFA R/D-type controller)."""
MAX_CYCLES = 40_000
"""Longest a primitive may run in a trial (140 s at the cycle)."""
SHORT_SPIRAL = {"insertion.spiral.max_radius_mm": 1.0, "insertion.spiral.turns": 3.0}
"""The trial starts within the opening's capture: a short spiral is enough to enter."""


@dataclass(frozen=True)
class FitTrial:
    """One attempt of the campaign.

    Attributes:
        scene: Scene name.
        peg: Held peg.
        hole: Opening tried.
        mate: Whether the opening mates the peg.
        quarter_turns: The yaw tried, in quarter turns from the opening's own.
        ended: The step the attempt ended at (``contact``, ``spiral``, ``seat``, ``verify``).
        accepted: The executive's verdict: inserted.
        seated: The contact model's truth: seated in a mate.
        reason: Why the attempt ended.
        depth_mm: Drop below the reference where the probe ended, mm (None before it).
        fit_axes_deg: The probe's axes, degrees from the tool's x axis.
        fit_play_mm: Compliance-free play measured along each.
        max_play_mm: The play the verdict allowed along each.
        reseats: Re-seats made after the push stopped short.
    """

    scene: str
    peg: str
    hole: str
    mate: bool
    quarter_turns: int
    ended: str
    accepted: bool
    seated: bool
    reason: str
    depth_mm: float | None = None
    fit_axes_deg: tuple[float, ...] | None = None
    fit_play_mm: tuple[float | None, ...] | None = None
    max_play_mm: tuple[float, ...] | None = None
    reseats: int = 0

    @property
    def false_success(self) -> bool:
        """Accepted although not seated in a mate."""
        return self.accepted and not self.seated

    @property
    def false_rejection(self) -> bool:
        """Seated in a mate, yet rejected."""
        return self.seated and not self.accepted


class _StiffArm:
    """Runs primitives against a contact model: the measured pose is the commanded one, the
    force reads with the simulated sensor's noise (``sim.force_noise_n``)."""

    def __init__(
        self, model: ContactModel, start: MotionState, rng: np.random.Generator, noise_n: float
    ) -> None:
        self.model = model
        self.state = start
        self.now = 0.0
        self._rng = rng
        self._noise_n = noise_n
        self._wrench = self._read()

    def _read(self) -> Wrench:
        raw = self.model.update(self.state.pose).wrench
        noisy = raw[:3] + self._rng.normal(0.0, self._noise_n, 3)
        return Wrench(noisy, raw[3:].copy(), self.now)

    def run(self, primitive: Primitive) -> PrimitiveStatus:
        primitive.begin(self.state, CYCLE_S, self.now)
        for _ in range(MAX_CYCLES):
            self.state = primitive.update(self.state.pose, self._wrench, self.now)
            self.now += CYCLE_S
            self._wrench = self._read()
            if primitive.done:
                return primitive.status
        primitive.abort(PrimitiveStatus.FAILED, f"{primitive.name}: no end in {MAX_CYCLES} cycles")
        return primitive.status


def run_trial(
    scene: Scene,
    peg: PegSpec,
    hole: PlacedHole,
    quarter_turns: int,
    config: Config,
    rng: np.random.Generator,
) -> FitTrial:
    """One attempt of a peg at an opening, judged as the executive judges it.

    Args:
        scene: The scene.
        peg: The held peg.
        hole: The opening tried.
        quarter_turns: Yaw of the attempt in quarter turns from the opening's own.
        config: Configuration of the executive (the insertion and motion sections).
        rng: Draws the position, yaw and tilt errors and the sensor noise.

    Returns:
        The trial.
    """
    tilt = tuple(float(v) for v in rng.normal(0.0, math.radians(0.5), 2))
    model = ContactModel(
        scene,
        peg,
        stiffness_n_per_mm=config.sim.contact_stiffness_n_per_mm,
        lateral_stiffness_n_per_mm=config.sim.lateral_stiffness_n_per_mm,
        yaw_stiffness_nm_per_rad=config.sim.yaw_stiffness_nm_per_rad,
        tilt_stiffness_nm_per_rad=config.sim.tilt_stiffness_nm_per_rad,
        friction=config.sim.friction_coefficient,
        grasp_tilt_rad=(tilt[0], tilt[1]),
    )
    capture = hole.spec.capture_mm
    offset = rng.uniform(-capture, capture, 2)
    x, y = hole.to_world([tuple(offset)])[0]
    yaw = hole.yaw + quarter_turns * math.pi / 2.0 + float(rng.normal(0.0, math.radians(0.3)))
    top = scene.plate.top_z
    # The plate height touched beside the hole, with the arm's error between two poses.
    reference = top + float(rng.normal(0.0, 0.05))
    start = MotionState.at_rest(tool_down_pose(float(x), float(y), top + 1.0, yaw))
    arm = _StiffArm(model, start, rng, config.sim.force_noise_n)
    mate = hole.index in {h.index for h in scene.mating_holes(peg)}
    common: dict[str, Any] = {
        "scene": scene.name,
        "peg": peg.name,
        "hole": hole.name,
        "mate": mate,
        "quarter_turns": quarter_turns,
    }
    expected = peg.seated_depth_mm

    def ended(step: str, reason: str, reseats: int = 0) -> FitTrial:
        state = model.state
        seated = bool(state is not None and state.seated)
        return FitTrial(
            **common, ended=step, accepted=False, seated=seated, reason=reason, reseats=reseats
        )

    descend = GuardedDescend(config, expected_surface_z_mm=reference)
    if arm.run(descend) is not PrimitiveStatus.SUCCEEDED:
        return ended("contact", descend.reason)
    drop = drop_below_contact(reference, float(arm.state.pose[2, 3]))
    if not has_entered(drop, config.insertion):
        spiral = SpiralSearch(reference, config)
        if arm.run(spiral) is not PrimitiveStatus.SUCCEEDED:
            return ended("spiral", spiral.reason)
    if expected is None:
        return ended("seat", "the peg has no insertion depth")
    seat = SeatPush(reference, expected, config)
    reseats = 0
    if arm.run(seat) is not PrimitiveStatus.SUCCEEDED:
        depth = seat.metrics.depth_mm
        short = depth is not None and is_short(depth, expected, config.insertion.seat)
        if not (short and config.insertion.seat.reseat_attempts):
            return ended("seat", seat.reason)
        reseat = Reseat(reference, expected, config)
        freed = arm.run(reseat) is PrimitiveStatus.SUCCEEDED
        reseats = reseat.metrics.reseats
        if not freed:
            return ended("seat", reseat.reason, reseats)
    wiggle = Wiggle(config)
    arm.run(wiggle)
    depth = drop_below_contact(reference, float(arm.state.pose[2, 3]))
    axes = wiggle.metrics.wiggle_axes_deg
    # The plug is held without a grasp yaw: its frame is the tool's.
    limits = travel_limits(
        mate_free_set(config.insertion.wiggle, free_set_mm(scene, peg)),
        axes,
        0.0,
        config.insertion.wiggle.play_tolerance_mm,
    )
    fit = judge_fit(
        wiggle.metrics.wiggle_fit_play_mm,
        axes,
        wiggle.metrics.wiggle_free,
        limits,
        config.insertion.wiggle.travel_mm,
    )
    depth_ok = is_seated(depth, expected, config.insertion.seat)
    state = model.state
    return FitTrial(
        **common,
        ended="verify",
        accepted=bool(depth_ok and fit.fits),
        seated=bool(state is not None and state.seated),
        reason=fit.reason if depth_ok else f"depth {depth:.2f} mm of {expected:.2f}",
        depth_mm=depth,
        fit_axes_deg=fit.axes_deg,
        fit_play_mm=fit.play_mm,
        max_play_mm=fit.max_play_mm,
        reseats=reseats,
    )


def campaign_config(config: Config) -> Config:
    """The configuration the trials run with: the executive's, with a short spiral."""
    return with_overrides(config, SHORT_SPIRAL, source="fit campaign")


def plan_trials(scene: Scene, trials: int, seed: int) -> list[tuple[str, str, int, int]]:
    """The trials of one scene: every peg at every opening and quarter turn, cycled.

    Args:
        scene: The scene.
        trials: How many.
        seed: Seeds each trial (its number is added).

    Returns:
        ``(peg, hole, quarter_turns, trial seed)`` per trial.
    """
    combos = [(p.name, h.name, k) for p in scene.pegs for h in scene.holes for k in range(4)]
    order = np.random.default_rng(seed).permutation(len(combos))
    return [(*combos[int(order[i % len(combos)])], seed + i) for i in range(trials)]


def run_planned(scene: Scene, plan: tuple[str, str, int, int], config: Config) -> FitTrial:
    """Runs one planned trial (a picklable unit of work for a process pool).

    Args:
        scene: The scene.
        plan: ``(peg, hole, quarter_turns, seed)`` from :func:`plan_trials`.
        config: The campaign's configuration (:func:`campaign_config`).

    Returns:
        The trial.
    """
    peg_name, hole_name, quarter_turns, seed = plan
    rng = np.random.default_rng(seed)
    return run_trial(scene, scene.peg(peg_name), scene.hole(hole_name), quarter_turns, config, rng)


def summarise(results: list[FitTrial]) -> dict[str, Any]:
    """Counts of the campaign, overall and by where the attempts ended.

    Args:
        results: The trials.

    Returns:
        ``trials``, ``false_successes``, ``seated_at_verify``, ``false_rejections``,
        ``not_seated_at_verify``, ``true_rejections_at_verify``, the rates, ``ended`` (a
        count per step), ``reseated`` (trials whose push stopped short and was re-seated)
        and ``reseated_to_verify`` (those a re-seat took to the probe), and the false
        successes themselves.
    """
    at_verify = [r for r in results if r.ended == "verify"]
    seated = [r for r in at_verify if r.seated]
    unseated = [r for r in at_verify if not r.seated]
    false_rejections = sum(r.false_rejection for r in seated)
    true_rejections = sum(not r.accepted for r in unseated)
    false = [asdict(r) for r in results if r.false_success]
    return {
        "trials": len(results),
        "false_successes": len(false),
        "seated_at_verify": len(seated),
        "false_rejections": false_rejections,
        "false_rejection_rate": false_rejections / len(seated) if seated else None,
        "not_seated_at_verify": len(unseated),
        "true_rejections_at_verify": true_rejections,
        "true_rejection_rate": true_rejections / len(unseated) if unseated else None,
        "ended": dict(Counter(r.ended for r in results)),
        "reseated": sum(r.reseats > 0 for r in results),
        "reseated_to_verify": sum(r.reseats > 0 and r.ended == "verify" for r in results),
        "false_success_trials": false,
    }


def _scene_trials(job: tuple[str, int, int, Config]) -> list[FitTrial]:
    """Every trial of one scene share, in one worker (the scene and its rasters load once)."""
    from bt_insert.sim.scene_file import load_scene

    scene_name, trials, seed, config = job
    scene = load_scene(scene_name, seed=seed)
    return [run_planned(scene, plan, config) for plan in plan_trials(scene, trials, seed)]


def run_fit_campaign(
    out_dir: Path,
    *,
    scenes: Sequence[str],
    trials: int,
    seed: int,
    workers: int = 1,
    base: Config | None = None,
    chunk: int = 25,
) -> tuple[dict[str, Any], dict[str, Path]]:
    """Runs the campaign over scenes and writes ``results.json``.

    Args:
        out_dir: Output folder (created).
        scenes: Built-in scene names or scene files; the trials are split evenly.
        trials: Trials in all.
        seed: Campaign seed (each chunk of trials gets its own).
        workers: Processes.
        base: Executive configuration (default: the defaults).
        chunk: Trials per unit of work.

    Returns:
        The summary (with one per scene under ``scenes``) and the files written.

    Raises:
        InputError: If ``trials`` or ``workers`` is not positive, or no scene is named.
    """
    if trials < 1 or workers < 1 or not scenes:
        raise InputError("eval fit: --trials and --workers must be positive and a scene named")
    config = campaign_config(base or Config())
    share = [trials // len(scenes) + (i < trials % len(scenes)) for i in range(len(scenes))]
    jobs = []
    for index, (name, count) in enumerate(zip(scenes, share, strict=True)):
        for start in range(0, count, chunk):
            job_seed = seed + 1_000_003 * index + start
            jobs.append((name, min(chunk, count - start), job_seed, config))
    results: list[FitTrial] = []
    if workers == 1:
        for job in jobs:
            results.extend(_scene_trials(job))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for batch in pool.map(_scene_trials, jobs):
                results.extend(batch)
    summary = summarise(results)
    summary["scenes"] = {
        name: {
            k: v
            for k, v in summarise([r for r in results if r.scene == name]).items()
            if k != "false_success_trials"
        }
        for name in sorted({r.scene for r in results})
    }
    summary["seed"] = seed
    folder = prepare_dir(out_dir)
    path = write_text(
        folder / "results.json",
        json.dumps({**summary, "trials_run": [asdict(r) for r in results]}, indent=1),
    )
    return summary, {"results": path}


def format_summary(summary: dict[str, Any]) -> str:
    """The campaign's table: one row per scene and the total.

    Args:
        summary: From :func:`run_fit_campaign`.

    Returns:
        Text for the terminal.
    """
    header = (
        f"{'scene':<16}{'trials':>8}{'verify':>8}{'seated':>8}{'accepted':>10}"
        f"{'false0':>8}{'false rej':>11}{'true rej':>10}"
    )
    rows = [header, "-" * len(header)]

    def row(name: str, s: dict[str, Any]) -> str:
        at_verify = s["seated_at_verify"] + s["not_seated_at_verify"]
        accepted = s["seated_at_verify"] - s["false_rejections"] + s["false_successes"]
        return (
            f"{name:<16}{s['trials']:>8}{at_verify:>8}{s['seated_at_verify']:>8}{accepted:>10}"
            f"{s['false_successes']:>8}{s['false_rejections']:>11}"
            f"{s['true_rejections_at_verify']:>10}"
        )

    rows += [row(name, s) for name, s in summary["scenes"].items()]
    rows += ["-" * len(header), row("total", summary)]

    def rate(value: float | None) -> str:
        return "n/a" if value is None else f"{100.0 * value:.1f} %"

    rows.append(
        f"false successes {summary['false_successes']}; at the verdict: false rejections "
        f"{rate(summary['false_rejection_rate'])} of seated pegs, true rejections "
        f"{rate(summary['true_rejection_rate'])} of pegs not seated; attempts ended at: "
        + ", ".join(f"{k} {v}" for k, v in sorted(summary["ended"].items()))
        + f"; re-seated {summary['reseated']}, of which {summary['reseated_to_verify']} "
        "reached the probe"
    )
    return "\n".join(rows)
