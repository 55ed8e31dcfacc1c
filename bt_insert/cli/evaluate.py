"""``bt-insert eval``: the matching benchmark, the end-to-end evaluation, the fault campaign
and the retry study."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from bt_insert.cli.help import add_verb
from bt_insert.errors import Outcome

if TYPE_CHECKING:
    from bt_insert.eval.backend import Backend


def cmd_eval_matching(args: argparse.Namespace) -> int:
    """``bt-insert eval matching DATASET``: the paper's Tables I/II on a dataset."""
    from bt_insert.config import load_config
    from bt_insert.eval.matching import run_matching

    scoring = load_config(args.config).scoring
    report, files = run_matching(
        args.dataset,
        scorer=args.scorer,
        variant=args.variant,
        out_dir=Path(args.out),
        scoring=scoring,
    )
    print(report.format_table())
    for role, path in files.items():
        print(f"{role}: {path}")
    return 0


def backend_from_args(args: argparse.Namespace) -> Backend:
    """The backend that ``--backend``, ``--address`` and ``--workers`` name.

    A local VLM scorer (``--scorer vlm``) reserves one GPU per Ray worker when the cluster
    has GPUs.

    Args:
        args: Parsed arguments of an evaluation verb (see :func:`add_backend_arguments`).

    Returns:
        The backend, a context manager that releases it.
    """
    from bt_insert.eval.backend import make_backend

    return make_backend(
        args.backend,
        workers=args.workers,
        address=args.address,
        gpus_per_worker=1.0 if getattr(args, "scorer", None) == "vlm" else 0.0,
    )


def add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds ``--backend``, ``--address`` and ``--workers`` to an evaluation verb.

    Args:
        parser: The verb's parser.
    """
    from bt_insert.eval.backend import BACKENDS

    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="where episodes run: local processes (default) or a Ray cluster",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="Ray cluster to join (auto, ray://host:port); default: start Ray on this machine",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="episodes run side by side (local default 1; ray default every CPU, "
        "or every GPU with --scorer vlm)",
    )


def cmd_eval_e2e(args: argparse.Namespace) -> int:
    """``bt-insert eval e2e``: the full tree on every (placement, peg) pair."""
    from bt_insert.config import load_config
    from bt_insert.eval.e2e import format_report, run_e2e

    base = load_config(args.config)
    with backend_from_args(args) as backend:
        results, files = run_e2e(
            Path(args.out),
            scene=args.scene,
            placements=args.placements,
            seed=args.seed,
            scorer=args.scorer,
            pegs=args.peg,
            base=base,
            preset=args.preset,
            backend=backend,
            progress=not args.quiet,
            sequential=args.sequential,
        )
    print(format_report(results))
    for role, path in files.items():
        print(f"{role}: {path}")
    return _stopped_exit_code(results)


def cmd_eval_faults(args: argparse.Namespace) -> int:
    """``bt-insert eval faults``: seeded episodes with injected faults, judged."""
    from bt_insert.config import load_config
    from bt_insert.eval.faults import format_table, run_campaign

    with backend_from_args(args) as backend:
        results, files = run_campaign(
            Path(args.out),
            episodes=args.episodes,
            seed=args.seed,
            scene=args.scene,
            pegs=args.peg,
            kinds=args.kind,
            backend=backend,
            base=load_config(args.config),
            max_onset_s=args.max_onset,
            max_perception_onset_s=args.max_perception_onset,
            progress=not args.quiet,
        )
    print(format_table(results))
    for role, path in files.items():
        print(f"{role}: {path}")
    if results["stopped"] is not None:
        print(f"stopped by {results['stopped']}: results.json holds the episodes run so far")
        return int(Outcome.stopped_by(str(results["stopped"])))
    totals = results["totals"]
    clean = not (
        totals["uncaught"]
        or totals["false_success"]
        or totals["missing_files"]
        or totals["inconsistent_exit"]
    )
    return 0 if clean else int(Outcome.NOT_INSERTED)


def _add_quiet(verb: argparse.ArgumentParser) -> None:
    verb.add_argument("-q", "--quiet", action="store_true", help="no progress bar; only the report")


def _floats(text: str) -> list[float]:
    try:
        return [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        message = f"expected comma-separated numbers, got {text!r}"
        raise argparse.ArgumentTypeError(message) from None


def _ints(text: str) -> list[int]:
    try:
        return [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        message = f"expected comma-separated integers, got {text!r}"
        raise argparse.ArgumentTypeError(message) from None


def cmd_eval_sweep(args: argparse.Namespace) -> int:
    """``bt-insert eval sweep``: e2e over scorer accuracy and retry depth."""
    from bt_insert.config import load_config, with_overrides
    from bt_insert.eval.sweep import format_sweep, run_sweep

    base = load_config(args.config)
    overrides: dict[str, object] = {}
    if args.inner is not None:
        overrides["scoring.surrogate.inner"] = args.inner
    if args.yaw_candidates is not None:
        overrides["scoring.yaw_candidates"] = args.yaw_candidates
    if overrides:
        base = with_overrides(base, overrides, source="eval sweep")
    with backend_from_args(args) as backend:
        results, files = run_sweep(
            Path(args.out),
            scene=args.scene,
            placements=args.placements,
            seed=args.seed,
            accuracies=args.accuracy,
            flip_rates=args.flip_rate,
            n_ids=args.n_id,
            n_se2s=args.n_se2,
            backend=backend,
            pegs=args.peg,
            base=base,
            preset=args.preset,
            progress=not args.quiet,
        )
    print(format_sweep(results))
    for role, path in files.items():
        print(f"{role}: {path}")
    return _stopped_exit_code(results)


def cmd_eval_fit(args: argparse.Namespace) -> int:
    """``bt-insert eval fit``: the insertion verdict against every opening, judged."""
    from bt_insert.config import load_config
    from bt_insert.eval.fit_campaign import format_summary, run_fit_campaign

    summary, files = run_fit_campaign(
        Path(args.out),
        scenes=args.scene or ["nuc-backpanel", "connectors", "printed", "puzzle"],
        trials=args.trials,
        seed=args.seed,
        workers=args.workers,
        base=load_config(args.config),
    )
    print(format_summary(summary))
    for role, path in files.items():
        print(f"{role}: {path}")
    return 0 if summary["false_successes"] == 0 else int(Outcome.NOT_INSERTED)


def add_commands(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``eval matching``, ``eval e2e``, ``eval sweep`` and ``eval faults`` to the command line.

    Args:
        commands: The sub-parsers of ``bt-insert``.
    """
    from bt_insert.config import SCORERS

    evaluate = commands.add_parser(
        "eval", help="benchmarks: matching tables, end-to-end"
    ).add_subparsers(dest="eval_command", required=True)
    matching = add_verb(
        evaluate,
        "matching",
        "peg-hole matching tables on a dataset folder",
        "Scores every peg against every hole of a matching dataset and prints the paper's "
        "Tables I/II (identification and SE(2) accuracy) for one scorer and prompt variant.",
        [
            "bt-insert scene dataset --out data && bt-insert eval matching data",
            "bt-insert eval matching data --scorer vlm --config vlm.yaml --variant cross",
        ],
    )
    matching.add_argument("dataset", help="dataset folder (from bt-insert scene dataset)")
    matching.add_argument(
        "--scorer",
        choices=SCORERS,
        default="default",
        help="scorer to evaluate (default: the geometric one)",
    )
    matching.add_argument(
        "--variant",
        choices=("two", "cross", "angled", "three", "name", "noprob", "feature"),
        default="two",
        help="prompt or baseline variant of the paper (default: two views)",
    )
    matching.add_argument(
        "--config", default=None, help="configuration YAML (scoring section: model, server)"
    )
    matching.add_argument("--out", default="eval-matching", help="output folder")
    matching.set_defaults(handler=cmd_eval_matching)
    e2e = add_verb(
        evaluate,
        "e2e",
        "end-to-end insertions on random placements",
        "Runs the whole tree on the simulated cell for every (placement, peg) pair and "
        "reports the success rate with its error budget (localisation, yaw, forces).",
        [
            "bt-insert eval e2e --scene nuc-backpanel --placements 12 --seed 0 --out e2e",
            "bt-insert eval e2e --peg hdmi --peg usb-a --workers 2",
            "bt-insert eval e2e --backend ray --address auto --placements 100",
            "bt-insert eval e2e --sequential --placements 12 --out e2e-sequential",
        ],
    )
    _add_episode_options(e2e, "eval-e2e")
    e2e.add_argument(
        "--scorer",
        choices=SCORERS,
        default="default",
        help="scorer (default: the geometric one)",
    )
    e2e.add_argument(
        "--sequential",
        action="store_true",
        help="run each placement's pegs one after another on one cell, each starting from "
        "the corrections the earlier verified insertions left (default: independent)",
    )
    add_backend_arguments(e2e)
    _add_quiet(e2e)
    e2e.set_defaults(handler=cmd_eval_e2e)
    from bt_insert.eval.sweep import (
        DEFAULT_ACCURACIES,
        DEFAULT_FLIP_RATES,
        DEFAULT_N_ID,
        DEFAULT_N_SE2,
    )

    sweep = add_verb(
        evaluate,
        "sweep",
        "the retry study: e2e over scorer accuracy and retry depth",
        "Runs eval e2e with the surrogate scorer for every combination of identification "
        "accuracy, yaw-flip rate, N_ID and N_SE2, and draws success against accuracy beside "
        "an independent-failure model and the paper's 33/60 and 53/60. results.json is "
        "rewritten after every episode.",
        [
            "bt-insert eval sweep --placements 12 --out sweep",
            "bt-insert eval sweep --accuracy 0.6,0.9,1 --flip-rate 0.24 --n-id 1,2 --n-se2 1,2",
        ],
    )
    _add_episode_options(sweep, "eval-sweep")
    add_backend_arguments(sweep)
    sweep.add_argument(
        "--accuracy",
        type=_floats,
        default=list(DEFAULT_ACCURACIES),
        help="identification accuracies, comma-separated (default 0.6,0.75,37/41,1)",
    )
    sweep.add_argument(
        "--flip-rate",
        type=_floats,
        default=list(DEFAULT_FLIP_RATES),
        help="yaw-flip rates of keyed shapes, comma-separated (default 0,10/41)",
    )
    sweep.add_argument(
        "--n-id", type=_ints, default=list(DEFAULT_N_ID), help="N_ID values (default 1,2,3)"
    )
    sweep.add_argument(
        "--n-se2",
        type=_ints,
        default=list(DEFAULT_N_SE2),
        help="N_SE2 values (default 1,2,3,4; above 4 needs --yaw-candidates fine)",
    )
    sweep.add_argument(
        "--inner",
        choices=("default", "vlm", "remote"),
        default=None,
        help="scorer the surrogate takes as right (default: the configuration's, geometric)",
    )
    sweep.add_argument(
        "--yaw-candidates",
        choices=("rect4", "fine"),
        default=None,
        help="yaw hypotheses (default: the configuration's)",
    )
    _add_quiet(sweep)
    sweep.set_defaults(handler=cmd_eval_sweep)
    from bt_insert.config import FAULT_KINDS

    faults = add_verb(
        evaluate,
        "faults",
        "fault campaign: injected faults judged against the truth",
        "Runs seeded episodes on the simulated cell, each with one fault drawn from "
        "sim.faults' kinds (CAN, wrench, MELFA link, camera, scorer, background jobs), and "
        "checks every episode against the simulator's truth: uncaught exceptions, false "
        "successes, missing files, the exit code against the fault's documented outcome, "
        "the stop ramp and force excursions. Exits 1 when any episode fails a check.",
        [
            "bt-insert eval faults --episodes 200 --workers 2 --out faults",
            "bt-insert eval faults --kind can_drop --kind melfa_lost --episodes 20",
        ],
    )
    faults.add_argument("--episodes", type=int, default=100, help="episodes (default 100)")
    faults.add_argument("--seed", type=int, default=0, help="campaign seed")
    faults.add_argument("--scene", default="nuc-backpanel", help="scene name or YAML file")
    faults.add_argument(
        "--peg", action="append", default=None, help="peg to draw from (repeatable; default: all)"
    )
    faults.add_argument(
        "--kind",
        action="append",
        choices=tuple(FAULT_KINDS),
        default=None,
        metavar="KIND",
        help="fault kind to draw from (repeatable; default: all): " + ", ".join(FAULT_KINDS),
    )
    faults.add_argument(
        "--max-onset",
        type=float,
        default=20.0,
        help="latest fault onset drawn, simulated seconds (default 20)",
    )
    faults.add_argument(
        "--max-perception-onset",
        type=float,
        default=6.0,
        help="latest onset drawn for the camera, scorer and background-job faults, whose "
        "opportunities all come while the cell perceives (default 6)",
    )
    add_backend_arguments(faults)
    faults.add_argument(
        "--config", default=None, help="configuration YAML to start from (its sim.faults stay)"
    )
    faults.add_argument("--out", default="eval-faults", help="output folder")
    _add_quiet(faults)
    faults.set_defaults(handler=cmd_eval_faults)
    fit = add_verb(
        evaluate,
        "fit",
        "adversarial campaign of the insertion verdict: every peg at every opening",
        "Puts each peg of the scenes over every opening at the four quarter-turn yaws, with "
        "drawn position, yaw and tilt errors, and runs descent, spiral, seat push (with its "
        "re-seats when it stops short) and the lateral fit probe against the simulator's "
        "contact model; counts false successes "
        "(inserted claimed, not seated in a mate) and the verdict's false and true "
        "rejection rates. Exits 1 when there is any false success.",
        [
            "bt-insert eval fit --trials 2000 --workers 2 --out fit",
            "bt-insert eval fit --scene nuc-backpanel --trials 200",
        ],
    )
    fit.add_argument(
        "--scene",
        action="append",
        default=None,
        help="scene name or YAML file (repeatable; default: the four built-in scenes)",
    )
    fit.add_argument("--trials", type=int, default=400, help="trials in all (default 400)")
    fit.add_argument("--seed", type=int, default=0, help="campaign seed")
    fit.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    fit.add_argument("--config", default=None, help="configuration YAML (insertion, motion)")
    fit.add_argument("--out", default="eval-fit", help="output folder")
    fit.set_defaults(handler=cmd_eval_fit)


def _add_episode_options(parser: argparse.ArgumentParser, out_default: str) -> None:
    """The options of every evaluation that runs episodes on the simulated cell."""
    from bt_insert.config import SIM_PRESETS

    parser.add_argument("--scene", default="nuc-backpanel", help="scene name or YAML file")
    parser.add_argument(
        "--placements", type=int, default=12, help="random plate placements (default 12)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the first placement")
    parser.add_argument(
        "--peg", action="append", default=None, help="peg to hold (repeatable; default: all)"
    )
    parser.add_argument(
        "--preset",
        choices=SIM_PRESETS,
        default=None,
        help="error preset of the simulated cell (default: the configuration's, realistic)",
    )
    parser.add_argument("--config", default=None, help="configuration YAML to start from")
    parser.add_argument("--out", default=out_default, help="output folder")


def _stopped_exit_code(results: dict[str, object]) -> int:
    """0, or the exit code of the signal that stopped an evaluation (saying what was kept)."""
    if results["stopped"] is None:
        return 0
    print(f"stopped by {results['stopped']}: results.json holds the episodes run so far")
    return int(Outcome.stopped_by(str(results["stopped"])))
