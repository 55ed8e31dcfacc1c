"""The three-hole test scene: a small plate that keeps whole-tree tests fast."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from bt_insert.config import Config
from bt_insert.testing import sim_cell_config

THREE_HOLES = str(Path(__file__).parent / "data" / "three-holes.yaml")


def three_holes_config(**overrides: Any) -> Config:
    """The simulated cell on the three-hole plate, HDMI peg, seed 1; ``__`` keys for dots.

    The cell is ideal (``sim.preset: ideal``): these tests are about the tree's logic, not the
    cell's errors (``test_sim_errors``); an override may set another preset.
    """
    values: dict[str, Any] = {"sim__preset": "ideal", **overrides}
    return sim_cell_config(scene=THREE_HOLES, peg="hdmi", seed=1, **values)


SHORT_SPIRAL = {"insertion__spiral__max_radius_mm": 1.0, "insertion__spiral__turns": 3.5}
"""The default spiral's pitch (0.29 mm) out to 1 mm instead of 6: on the ideal cell, whose
insertion offsets stay below 0.3 mm, it still finds the hole, and it gives up on a wrong hole
or yaw after 11 mm of path instead of 400. For the tests of what comes after the search."""
