"""The insertion tree: detect, rank, estimate yaw, then ranked fallbacks over holes and yaws.

::

    Insert (Parallel: succeed when Work succeeds, fail when either fails)
    ├── Force Guard
    └── Work (Sequence, memory)
        ├── Perceive (Sequence, memory): Tare At Start, Move To Overview, Detect Holes,
        │                                 Capture Views, Rank Holes
        └── Try Holes (Selector, memory)             up to N_ID holes, best first
            └── Hole K (Sequence, memory)
                ├── Estimate Yaw K
                ├── Plate Height K (Selector, memory)  when insertion.touch.enabled
                │   ├── Plate From Neighbour K         (a hole nearby was touched)
                │   ├── Touch K (Sequence, memory): Retract, Move Beside K, Tare Beside K,
                │   │                               Touch Plate K
                │   └── Perceived Height K             (the touch failed: perception's height)
                └── Try Yaws K (Selector, memory)    up to N_SE2 yaws, best first
                    └── Attempt K J (Sequence, memory):
                        Hole Open K J, Retract, Approach K J, Tare K J, Contact, Spiral,
                        Seating K J, Verify Inserted
                        Seating K J (Selector, memory): Seat K J, else Reseat K J
                                    (Seat K J alone with insertion.seat.reseat_attempts 0)

Selectors keep memory so a hypothesis that failed is never re-run; every attempt starts
with a retract to the safe height, so the next hypothesis begins clear of the plate. Each
attempt aims at the hole's belief, updated by what the earlier attempts at it felt, and
Hole Open skips the remaining yaws of a hole the evidence shows is not the mate. The
touch beside a hole is the prior of the rim height its attempts judge depths from. A push
that stops short of the insertion depth is followed by up to
``insertion.seat.reseat_attempts`` re-seats before the attempt fails. The force-torque
sensor is tared at rest in free space before the run, before each plate touch and before
each contact (``cell.ft.tare``; :mod:`bt_insert.tare`).
"""

from __future__ import annotations

import py_trees

from bt_insert.behaviours.insertion import (
    Approach,
    Contact,
    HoleOpen,
    MoveBeside,
    PlateFromNeighbour,
    Reseat,
    Retract,
    Seat,
    Spiral,
    TouchPlate,
    VerifyInserted,
)
from bt_insert.behaviours.matching import EstimateYaw, RankHoles
from bt_insert.behaviours.perception import CaptureViews, DetectHoles, MoveToOverview
from bt_insert.behaviours.safety import ForceGuard
from bt_insert.behaviours.tare import Tare
from bt_insert.config import Config


def create_perceive(name: str = "Perceive") -> py_trees.composites.Sequence:
    """The perception half shared by the insertion and the perception-only trees.

    Args:
        name: Name of the sequence.

    Returns:
        Tare the sensor, move to the overview, detect, capture the views, rank the holes.
    """
    return py_trees.composites.Sequence(
        name,
        memory=True,
        children=[
            Tare("Tare At Start"),
            MoveToOverview(),
            DetectHoles(),
            CaptureViews(),
            RankHoles(),
        ],
    )


def create_seating(suffix: str, reseats: int) -> py_trees.behaviour.Behaviour:
    """The seat push, followed by the re-seats when it stops short.

    Args:
        suffix: The attempt's ``K J``.
        reseats: ``insertion.seat.reseat_attempts``; 0 leaves the push alone.

    Returns:
        Seat K J, or the selector Seating K J: Seat K J, else Reseat K J.
    """
    if reseats == 0:
        return Seat(f"Seat {suffix}")
    return py_trees.composites.Selector(
        f"Seating {suffix}",
        memory=True,
        children=[Seat(f"Seat {suffix}", reseat_follows=True), Reseat(f"Reseat {suffix}")],
    )


def create_attempt(hole_rank: int, yaw_rank: int, reseats: int = 0) -> py_trees.composites.Sequence:
    """One insertion attempt at a hole and yaw hypothesis.

    Args:
        hole_rank: Rank of the hole (0 = best).
        yaw_rank: Rank of the yaw (0 = best).
        reseats: Re-seats after a push that stops short (``insertion.seat.reseat_attempts``).

    Returns:
        Check the hole is still open, retract, approach, tare, contact, spiral, seat (and
        re-seat), verify.
    """
    suffix = f"{hole_rank + 1} {yaw_rank + 1}"
    return py_trees.composites.Sequence(
        f"Attempt {suffix}",
        memory=True,
        children=[
            HoleOpen(hole_rank, f"Hole Open {suffix}"),
            Retract(f"Retract {suffix}"),
            Approach(hole_rank, yaw_rank),
            Tare(f"Tare {suffix}"),
            Contact(f"Contact {suffix}"),
            Spiral(f"Spiral {suffix}"),
            create_seating(suffix, reseats),
            VerifyInserted(f"Verify Inserted {suffix}"),
        ],
    )


def create_plate_height(hole_rank: int) -> py_trees.composites.Selector:
    """Touches the plate beside a hole; when that fails its attempts use perception's height.

    Args:
        hole_rank: Rank of the hole (0 = best).

    Returns:
        The selector: the height carried from a touched neighbour, else the touch, else a
        success (perception's height).
    """
    k = hole_rank + 1
    touch = py_trees.composites.Sequence(
        f"Touch {k}",
        memory=True,
        children=[
            Retract(f"Retract Beside {k}"),
            MoveBeside(hole_rank),
            Tare(f"Tare Beside {k}"),
            TouchPlate(hole_rank),
        ],
    )
    return py_trees.composites.Selector(
        f"Plate Height {k}",
        memory=True,
        children=[
            PlateFromNeighbour(hole_rank),
            touch,
            py_trees.behaviours.Success(f"Perceived Height {k}"),
        ],
    )


def guarded(name: str, work: py_trees.behaviour.Behaviour) -> py_trees.composites.Parallel:
    """Runs ``work`` beside a force guard: succeeds with it, fails when either fails.

    Args:
        name: Name of the parallel.
        work: The subtree to guard.

    Returns:
        The parallel; when it ends, the guard (still running) is stopped.
    """
    return py_trees.composites.Parallel(
        name,
        policy=py_trees.common.ParallelPolicy.SuccessOnSelected(children=[work], synchronise=False),
        children=[ForceGuard(), work],
    )


def create_root(config: Config | None = None) -> py_trees.behaviour.Behaviour:
    """Builds the insertion tree for ``config.insertion.n_id`` holes and ``n_se2`` yaws.

    Args:
        config: Full configuration; None for the defaults (what ``py-trees-render
            bt_insert.trees.insertion.create_root`` uses).

    Returns:
        The root behaviour; set it up with ``setup(context=Context(...))``.
    """
    insertion = (config or Config()).insertion
    holes = []
    for hole_rank in range(insertion.n_id):
        yaws = py_trees.composites.Selector(
            f"Try Yaws {hole_rank + 1}",
            memory=True,
            children=[
                create_attempt(hole_rank, yaw_rank, insertion.seat.reseat_attempts)
                for yaw_rank in range(insertion.n_se2)
            ],
        )
        height = [create_plate_height(hole_rank)] if insertion.touch.enabled else []
        holes.append(
            py_trees.composites.Sequence(
                f"Hole {hole_rank + 1}",
                memory=True,
                children=[EstimateYaw(hole_rank), *height, yaws],
            )
        )
    work = py_trees.composites.Sequence(
        "Work",
        memory=True,
        children=[
            create_perceive(),
            py_trees.composites.Selector("Try Holes", memory=True, children=holes),
        ],
    )
    return guarded("Insert", work)
