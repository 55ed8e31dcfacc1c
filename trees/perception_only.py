"""Perception-only tree for dry runs on a real cell: detect, rank and estimate yaw, no insertion."""

from __future__ import annotations

import py_trees

from bt_insert.behaviours.matching import EstimateYaw
from bt_insert.config import Config
from bt_insert.trees.insertion import create_perceive, guarded


def create_root(config: Config) -> py_trees.behaviour.Behaviour:
    """Builds the dry-run tree: the perception sequence, then yaw estimates for N_ID holes.

    Args:
        config: Full configuration.

    Returns:
        The root behaviour; the force guard still watches the moves to the view poses.
    """
    yaws = [EstimateYaw(rank) for rank in range(config.insertion.n_id)]
    work = py_trees.composites.Sequence(
        "Dry Run",
        memory=True,
        children=[
            create_perceive(),
            py_trees.composites.Sequence("Estimate Yaws", memory=True, children=yaws),
        ],
    )
    return guarded("Perceive Only", work)
