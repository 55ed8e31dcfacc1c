"""``bt-insert render LOG``: redraw one tick of a run's tick log."""

from __future__ import annotations

import argparse
from pathlib import Path

from bt_insert.cli.help import add_verb


def cmd_render(args: argparse.Namespace) -> int:
    """``bt-insert render LOG``: redraw one tick of a JSONL log."""
    from bt_insert.status import render_log

    files = render_log(Path(args.log), args.tick, Path(args.out), visited_only=args.visited_only)
    for role, path in files.items():
        print(f"{role}: {path}")
    return 0


def add_commands(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``render`` to the command line.

    Args:
        commands: The sub-parsers of ``bt-insert``.
    """
    render = add_verb(
        commands,
        "render",
        "redraw a tick of a ticks.jsonl log",
        "Rebuilds the tree at any tick of a run's log (keyframes plus deltas) and draws it as "
        "tick_K.dot/.svg/.png/.txt, coloured by status.",
        [
            "bt-insert render out/ticks.jsonl",
            "bt-insert render out/ticks.jsonl --tick 120 --out frames",
            "bt-insert render out/ticks.jsonl --visited-only",
        ],
    )
    render.add_argument("log", help="the run's ticks.jsonl")
    render.add_argument(
        "--tick",
        type=int,
        default=None,
        help="tick to draw: the state in force then (default: last)",
    )
    render.add_argument("--out", default="render", help="output folder (default: render)")
    render.add_argument(
        "--visited-only",
        action="store_true",
        help="draw only the branches visited on that tick: every other subtree is one node "
        "in its status, double outlined, with the number of behaviours it hides",
    )
    render.set_defaults(handler=cmd_render)
