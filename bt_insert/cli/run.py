"""``bt-insert run``: one insertion episode on the simulated or a real cell."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from bt_insert.cli.help import add_verb
from bt_insert.errors import InputError, Outcome

if TYPE_CHECKING:
    from bt_insert.config import Config
    from bt_insert.runner import RunObserver


def load_run_config(args: argparse.Namespace) -> Config:
    """The configuration of a run: CELL.yaml or the simulated defaults, plus the options.

    Args:
        args: Parsed ``run`` options.

    Returns:
        The configuration.

    Raises:
        InputError: On a bad file, option or combination of options.
    """
    from bt_insert.config import load_config, with_overrides, with_speed_fraction
    from bt_insert.emulation import emulated

    overrides: dict[str, object] = {}
    if args.cell in (None, "sim"):
        config = load_config(args.config)
        if args.cell is None and config.cell.kind == "real":
            raise InputError(
                f"--config {args.config}: describes a real cell (cell.kind: real), and "
                f"without --cell the run would be simulated; run the cell with --cell "
                f"{args.config}, or simulate with its settings with --cell sim"
            )
        overrides["cell.kind"] = "sim"
    else:
        config = load_config(args.cell)
        if args.config is not None:
            raise InputError("--config is for --cell sim; put the settings into CELL.yaml")
    for option, key in (
        ("scene", "sim.scene"),
        ("peg", "sim.peg"),
        ("seed", "sim.seed"),
        ("scorer", "scoring.scorer"),
        ("preset", "sim.preset"),
        ("noise", "sim.noise"),
    ):
        value = getattr(args, option)
        if value is not None:
            overrides[key] = value
    if args.emulate:
        if args.cell == "sim":
            raise InputError("--emulate runs a real cell's file: give it with --cell CELL.yaml")
        config = emulated(config)
    config = with_overrides(config, overrides, source="command line")
    return config if args.speed is None else with_speed_fraction(config, args.speed)


def render_every(value: Sequence[str]) -> int:
    """Parses ``--render final`` or ``--render every N``.

    Args:
        value: The option's words.

    Returns:
        The render period in ticks, 0 for the final render only.

    Raises:
        InputError: On anything else.
    """
    if list(value) == ["final"]:
        return 0
    if len(value) == 2 and value[0] == "every" and value[1].isdigit() and int(value[1]) > 0:
        return int(value[1])
    raise InputError(f"--render: expected 'final' or 'every N', got {' '.join(value)!r}")


def run_observers(args: argparse.Namespace) -> list[RunObserver]:
    """The episode hooks the options ask for: progress line, live viewer, MCAP recorder.

    Args:
        args: Parsed ``run`` options.

    Returns:
        The observers, live viewer started.

    Raises:
        InputError: If the live port cannot be bound or the recorder cannot start.
    """
    observers: list[RunObserver] = []
    if not args.quiet:
        from bt_insert.cli.progress import ProgressLine

        observers.append(ProgressLine())
    if args.live is not None:
        from bt_insert.viewer.live import LiveServer

        server = LiveServer(args.live).start()
        print(f"live view: {server.url}", file=sys.stderr, flush=True)
        observers.append(server)
    if args.record is not None:
        from bt_insert.recording import McapRecorder

        observers.append(McapRecorder(Path(args.record)))
    return observers


def cmd_run(args: argparse.Namespace) -> int:
    """``bt-insert run``: one episode, summary printed, files written."""
    from bt_insert.cli.tree_spec import BUILT_IN, load_factory
    from bt_insert.factory import build_cell
    from bt_insert.runner import format_summary, run_episode

    config = load_run_config(args)
    period = render_every(args.render)
    tree = args.tree if args.tree in BUILT_IN else load_factory(args.tree)
    observers = run_observers(args)
    try:
        result = run_episode(
            config,
            Path(args.out),
            build_cell,
            tree=tree,
            render_every=period,
            render_visited_only=args.visited_only,
            observers=observers,
        )
    finally:
        for observer in observers:
            close = getattr(observer, "close", None)
            if close is not None:
                close()
    print(format_summary(result))
    if result.error is not None and result.outcome == Outcome.ERROR:
        print(result.error, file=sys.stderr)
    return int(result.outcome)


def _port(value: str) -> int:
    if not value.isdigit() or not 0 <= int(value) <= 65535:
        raise argparse.ArgumentTypeError(f"not a TCP port: {value!r}")
    return int(value)


def add_commands(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``run`` to the command line.

    Args:
        commands: The sub-parsers of ``bt-insert``.
    """
    from bt_insert.config import SCORERS, SIM_PRESETS

    run = add_verb(
        commands,
        "run",
        "run one insertion episode",
        "Runs one insertion episode on the simulated cell or a real one and writes, into "
        "--out: ticks.jsonl, tree.dot/.svg/.png/.txt, overview.png, views/ and summary.json. "
        "A progress line (phase, attempt, force) shows on a terminal. The exit code is the "
        "outcome: 0 inserted, 1 not inserted, 2 bad input, 3 safety abort.",
        [
            "bt-insert run --scene nuc-backpanel --peg hdmi --seed 0 --out out",
            "bt-insert run --scene printed --peg square --live 8765   # watch it in a browser",
            "bt-insert run --seed 3 --record run.mcap --render every 50",
            "bt-insert run --cell CELL.yaml --tree perception --out dry   # real cell, dry run",
            "bt-insert run --cell CELL.yaml --emulate --scene nuc-backpanel --peg hdmi",
            "bt-insert run --cell CELL.yaml --speed 0.25 --out first   # slow first insertion",
            "bt-insert run --tree examples.wide_spiral:create_root   # a tree of your own",
        ],
    )
    run.add_argument(
        "--cell",
        default=None,
        metavar="sim|CELL.yaml",
        help="'sim' (default) for the simulated cell, or the YAML file of a real cell",
    )
    run.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="configuration YAML for the simulated cell (any subset of the sections); one "
        "with cell.kind: real is refused unless --cell sim is given",
    )
    run.add_argument(
        "--scene",
        default=None,
        metavar="NAME|FILE",
        help="simulated scene: nuc-backpanel, printed, puzzle, connectors or a scene YAML",
    )
    run.add_argument(
        "--peg", default=None, metavar="NAME", help="the peg held, by name (e.g. hdmi, usb-a)"
    )
    run.add_argument(
        "--seed", type=int, default=None, metavar="S", help="seed of the simulated placement"
    )
    run.add_argument(
        "--scorer",
        choices=SCORERS,
        default=None,
        help="hole and yaw scorer: default (geometric, no weights), vlm (local model), remote, "
        "surrogate (scoring.surrogate.inner with a VLM's errors at set rates)",
    )
    run.add_argument(
        "--preset",
        choices=SIM_PRESETS,
        default=None,
        help="error preset of the simulated cell: ideal, realistic (default) or harsh (2x)",
    )
    run.add_argument(
        "--noise",
        choices=("none", "realistic", "harsh"),
        default=None,
        help="camera sensor model of the simulated cell (default: the preset's)",
    )
    run.add_argument(
        "--emulate",
        action="store_true",
        help="with --cell CELL.yaml: run the real cell's own file against emulated devices "
        "(MELFA emulator over loopback UDP, simulated RFT on the lockstep CAN bus, simulated "
        "camera on --scene), to find a mistake before the arm moves",
    )
    run.add_argument(
        "--speed",
        type=float,
        default=None,
        metavar="F",
        help="scale every speed and acceleration limit by F in (0, 1], e.g. 0.25 for the "
        "first runs on a real cell",
    )
    run.add_argument(
        "--tree",
        default="insertion",
        metavar="insertion|perception|MODULE:FUNCTION",
        help="insertion (default); perception: detect, rank and estimate yaw, no insertion; "
        "or a tree of your own: MODULE:FUNCTION names create_root(config) returning the root "
        "behaviour, imported from the current folder (e.g. examples.wide_spiral:create_root)",
    )
    run.add_argument(
        "--out",
        default="out",
        metavar="DIR",
        help="output folder (default: out); what an earlier run left there (ticks.jsonl, "
        "tree.*, overview.png, summary.json, views/, snapshots/) is removed first",
    )
    run.add_argument(
        "--render",
        nargs="+",
        default=["final"],
        metavar="final|every N",
        help="render the final tree only (default) or also every N ticks into snapshots/",
    )
    run.add_argument(
        "--visited-only",
        action="store_true",
        help="draw only the visited branches in tree.dot/.svg/.png and snapshots/: every "
        "other subtree is one node in its status (tree.txt stays whole)",
    )
    run.add_argument(
        "--live",
        nargs="?",
        type=_port,
        const=8765,
        default=None,
        metavar="PORT",
        help="serve the live viewer on http://127.0.0.1:PORT/ during the run (default 8765)",
    )
    run.add_argument(
        "--record",
        default=None,
        metavar="FILE.mcap",
        help="record tree, wrench, poses, camera frames and holes to an MCAP file (Foxglove)",
    )
    run.add_argument(
        "-q", "--quiet", action="store_true", help="no progress line; only the summary"
    )
    run.set_defaults(handler=cmd_run)
