"""A tree of your own: the insertion tree with every spiral swapped for a search of yours.

From the top folder of the clone::

    bt-insert run --tree examples.wide_spiral:create_root --out out

The search here, **Wide Spiral**, walks a spiral wider than the configured one at the same
pitch, for a cell whose perception leaves larger hole-centre errors than the spiral covers
(``insertion.spiral.max_radius_mm`` is sized to the realistic preset's 95th percentile). It is
a behaviour like any of the library's: it subclasses :class:`bt_insert.behaviours.insertion.Spiral`
and returns its own motion primitive, so the attempt records, the force guard and the
preemption all work as with the built-in spiral.
"""

from __future__ import annotations

import py_trees

from bt_insert.behaviours.insertion import Spiral
from bt_insert.config import Config
from bt_insert.motion.primitives import Primitive, SpiralSearch
from bt_insert.motion.spiral import ArchimedeanSpiral
from bt_insert.trees import insertion


class WideSpiral(Spiral):
    """A spiral ``widen`` times as wide as the attempt's (sized from the hole's belief), at the
    configured pitch.

    Args:
        name: Behaviour name.
        widen: Factor on the radius and the turns (the pitch stays the configured one).
    """

    def __init__(self, name: str = "Wide Spiral", widen: float = 1.5) -> None:
        super().__init__(name)
        self.widen = widen

    def make_primitive(self) -> Primitive:
        """The spiral search with the wider spiral, from the contact height."""
        config = self.context.config
        record = self.context.attempts.running()
        # The radius the attempt was sized to from the hole's belief, else the configured one.
        sized = None if record is None else record.search_radius_mm
        radius = self.widen * (sized or config.insertion.spiral.max_radius_mm)
        spiral = ArchimedeanSpiral(radius, radius / config.insertion.spiral.pitch_mm)
        return SpiralSearch(
            float(self.board.contact_height_mm), config, name=self.name, spiral=spiral
        )


def create_root(config: Config | None = None) -> py_trees.behaviour.Behaviour:
    """The library's insertion tree with every ``Spiral K J`` replaced by ``Wide Spiral K J``.

    Args:
        config: Full configuration; None for the defaults.

    Returns:
        The root behaviour.
    """
    root = insertion.create_root(config)
    for parent in list(root.iterate()):
        for child in list(parent.children):
            if type(child) is Spiral:
                wide = WideSpiral(child.name.replace("Spiral", "Wide Spiral"))
                parent.replace_child(child, wide)
    return root
