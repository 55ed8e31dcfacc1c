"""The ``bt-insert`` command line.

Exit codes: 0 inserted (or command succeeded), 1 not inserted, 2 bad input or
configuration, 3 safety abort.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

os.environ.setdefault("PY_TREES_DISABLE_COLORS", "1")
# Set before numpy loads: threaded BLAS on tall (N, 3) products is far slower on few cores
# and competes with the control loop.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from bt_insert.errors import DeviceError, InputError, SafetyAbort

if TYPE_CHECKING:
    from bt_insert.config import Config

EXIT_OK, EXIT_NOT_INSERTED, EXIT_BAD_INPUT, EXIT_SAFETY = 0, 1, 2, 3

Handler = Callable[[argparse.Namespace], int]


def _load_run_config(args: argparse.Namespace) -> Config:
    from bt_insert.config import load_config, with_overrides

    overrides: dict[str, object] = {}
    if args.cell == "sim":
        config = load_config(args.config)
        overrides["cell.kind"] = "sim"
    else:
        config = load_config(args.cell)
        if args.config is not None:
            raise InputError("--config is for --cell sim; put the settings into CELL.yaml")
    if args.scene is not None:
        overrides["sim.scene"] = args.scene
    if args.peg is not None:
        overrides["sim.peg"] = args.peg
    if args.seed is not None:
        overrides["sim.seed"] = args.seed
    if args.scorer is not None:
        overrides["scoring.scorer"] = args.scorer
    if args.noise is not None:
        overrides["sim.noise"] = args.noise
    return with_overrides(config, overrides, source="command line")


def _render_every(value: Sequence[str]) -> int:
    if list(value) == ["final"]:
        return 0
    if len(value) == 2 and value[0] == "every" and value[1].isdigit() and int(value[1]) > 0:
        return int(value[1])
    raise InputError(f"--render: expected 'final' or 'every N', got {' '.join(value)!r}")


def cmd_run(args: argparse.Namespace) -> int:
    """``bt-insert run``: one episode, summary printed, files written."""
    from bt_insert.runner import format_summary, run_episode

    config = _load_run_config(args)
    render_every = _render_every(args.render)
    result = run_episode(config, Path(args.out), tree=args.tree, render_every=render_every)
    print(format_summary(result))
    return int(result.outcome)


def cmd_render(args: argparse.Namespace) -> int:
    """``bt-insert render LOG``: redraw one tick of a JSONL log."""
    from bt_insert.status import render_log

    files = render_log(Path(args.log), args.tick, Path(args.out))
    for role, path in files.items():
        print(f"{role}: {path}")
    return EXIT_OK


def cmd_scene_render(args: argparse.Namespace) -> int:
    """``bt-insert scene render SCENE``: overview images and scene.json."""
    from bt_insert.sim.export import render_scene_files

    files = render_scene_files(args.scene, args.seed, Path(args.out), noise=args.noise)
    for role, path in files.items():
        print(f"{role}: {path}")
    return EXIT_OK


def cmd_scene_dataset(args: argparse.Namespace) -> int:
    """``bt-insert scene dataset``: a matching dataset rendered from the simulator."""
    from bt_insert.eval.synthetic import CATEGORIES, generate_dataset

    categories = args.category or CATEGORIES
    dataset = generate_dataset(
        Path(args.out), seed=args.seed, categories=categories, crop_px=args.size
    )
    for category in dataset.categories:
        print(f"{category.name}: {len(category.pegs)} pegs, {len(category.holes)} holes")
    print(f"dataset: {dataset.root}")
    return EXIT_OK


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
    return EXIT_OK


def cmd_eval_e2e(args: argparse.Namespace) -> int:
    """``bt-insert eval e2e``: the full tree on every (placement, peg) pair."""
    from bt_insert.config import load_config
    from bt_insert.eval.e2e import format_report, run_e2e

    results, files = run_e2e(
        Path(args.out),
        scene=args.scene,
        placements=args.placements,
        seed=args.seed,
        scorer=args.scorer,
        workers=args.workers,
        pegs=args.peg,
        base=load_config(args.config),
    )
    print(format_report(results))
    for role, path in files.items():
        print(f"{role}: {path}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every sub-command.

    Returns:
        The parser.
    """
    parser = argparse.ArgumentParser(prog="bt-insert", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log at debug level")
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser("run", help="run one insertion episode")
    run.add_argument("--cell", default="sim", help="'sim' or a CELL.yaml of a real cell")
    run.add_argument("--config", default=None, help="configuration YAML for the simulated cell")
    run.add_argument("--scene", default=None, help="simulated scene name or YAML file")
    run.add_argument("--peg", default=None, help="name of the peg held (simulated cell)")
    run.add_argument("--seed", type=int, default=None, help="seed of the simulated placement")
    run.add_argument("--scorer", choices=("default", "vlm", "remote"), default=None)
    run.add_argument("--noise", choices=("none", "realistic"), default=None)
    run.add_argument("--tree", choices=("insertion", "perception"), default="insertion")
    run.add_argument("--out", default="out", help="output folder")
    run.add_argument("--render", nargs="+", default=["final"], metavar="final|every N")
    run.set_defaults(handler=cmd_run)

    render = commands.add_parser("render", help="redraw a tick of a ticks.jsonl log")
    render.add_argument("log")
    render.add_argument("--tick", type=int, default=None, help="tick to draw (default: last)")
    render.add_argument("--out", default="render")
    render.set_defaults(handler=cmd_render)

    scene = commands.add_parser("scene", help="simulated scenes").add_subparsers(
        dest="scene_command", required=True
    )
    scene_render = scene.add_parser("render", help="render a scene's overview to files")
    scene_render.add_argument("scene")
    scene_render.add_argument("--seed", type=int, default=0)
    scene_render.add_argument("--out", default="scene")
    scene_render.add_argument("--noise", choices=("none", "realistic"), default="none")
    scene_render.set_defaults(handler=cmd_scene_render)
    scene_dataset = scene.add_parser(
        "dataset", help="render a matching dataset (printed, puzzle, connectors)"
    )
    scene_dataset.add_argument("--out", required=True, help="dataset folder to write")
    scene_dataset.add_argument(
        "--seed", type=int, default=0, help="seed of lighting, view noise and poses"
    )
    scene_dataset.add_argument(
        "--size", type=int, default=None, help="image size in pixels (default: views.crop_size_px)"
    )
    scene_dataset.add_argument(
        "--category",
        action="append",
        default=None,
        help="scene to render as a category (repeatable; default: printed, puzzle, connectors)",
    )
    scene_dataset.set_defaults(handler=cmd_scene_dataset)

    evaluate = commands.add_parser("eval", help="benchmarks").add_subparsers(
        dest="eval_command", required=True
    )
    matching = evaluate.add_parser("matching", help="peg-hole matching tables on a dataset folder")
    matching.add_argument("dataset")
    matching.add_argument("--scorer", choices=("default", "vlm", "remote"), default="default")
    matching.add_argument(
        "--variant",
        choices=("two", "cross", "angled", "three", "name", "noprob", "feature"),
        default="two",
    )
    matching.add_argument(
        "--config", default=None, help="configuration YAML (scoring section: model, server)"
    )
    matching.add_argument("--out", default="eval-matching", help="output folder")
    matching.set_defaults(handler=cmd_eval_matching)
    e2e = evaluate.add_parser("e2e", help="end-to-end insertions on random placements")
    e2e.add_argument("--scene", default="nuc-backpanel")
    e2e.add_argument("--placements", type=int, default=12)
    e2e.add_argument("--seed", type=int, default=0)
    e2e.add_argument(
        "--peg", action="append", default=None, help="peg to hold (repeatable; default: all)"
    )
    e2e.add_argument("--scorer", choices=("default", "vlm", "remote"), default="default")
    e2e.add_argument(
        "--workers", type=int, default=1, help="episodes run side by side in processes"
    )
    e2e.add_argument("--config", default=None, help="configuration YAML to start from")
    e2e.add_argument("--out", default="eval-e2e", help="output folder")
    e2e.set_defaults(handler=cmd_eval_e2e)

    from bt_insert.cellcheck import add_cell_commands

    add_cell_commands(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``bt-insert``.

    Args:
        argv: Arguments without the program name (default: ``sys.argv[1:]``).

    Returns:
        The exit code.
    """
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    handler: Handler = args.handler
    try:
        return handler(args)
    except InputError as error:
        print(f"bt-insert: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except SafetyAbort as error:
        print(f"bt-insert: safety abort: {error}", file=sys.stderr)
        return EXIT_SAFETY
    except DeviceError as error:
        print(f"bt-insert: device error: {error}", file=sys.stderr)
        return EXIT_SAFETY


if __name__ == "__main__":
    sys.exit(main())
