"""What the behaviours of a tree share at run time, handed to them in ``setup()``.

Trees are assembled from the configuration alone (``create_root(config)``); the runner
builds the cell and its services and passes a :class:`Context` through
``BehaviourTree.setup(context=...)``. Behaviours never construct hardware themselves.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from bt_insert.behaviours.attempts import AttemptLog
from bt_insert.behaviours.beliefs import HoleBeliefs
from bt_insert.cell import Cell
from bt_insert.config import Config
from bt_insert.records import BehaviourError
from bt_insert.tare import TareRecord
from bt_insert.worker import Worker

if TYPE_CHECKING:
    from bt_insert.motion.control_loop import ControlLoop
    from bt_insert.motion.loop_process import ProcessControlLoop
    from bt_insert.perception.segmentation import Segmenter
    from bt_insert.scoring.answer import Scorer


@dataclass
class Context:
    """Run-time services of one episode.

    Attributes:
        config: The configuration.
        cell: The robot cell.
        loop: The control loop that runs motion primitives.
        scorer: Peg-hole matching and yaw ranking.
        segmenter: Hole segmenter for the overview.
        worker: Background jobs (perception, scoring).
        attempts: The insertion attempts, the one writer of ``/insert/attempts``.
        beliefs: Each hole's believed position from perception and the attempts; built
            from ``insertion.belief`` unless given (with the cell's corrections).
        errors: Exceptions that ended behaviours in FAILURE, in order; the runner writes
            them to ``summary.json``.
        tares: The force-torque sensor's tares, in order (``summary.json``: ``tares``).
    """

    config: Config
    cell: Cell
    loop: ControlLoop | ProcessControlLoop
    scorer: Scorer
    segmenter: Segmenter
    worker: Worker
    beliefs: HoleBeliefs | None = None
    attempts: AttemptLog = field(init=False)
    errors: list[BehaviourError] = field(default_factory=list)
    tares: list[TareRecord] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.beliefs is None:
            self.beliefs = HoleBeliefs(self.config.insertion.belief)
        self.attempts = AttemptLog(self.cell.clock, on_close=self.hole_beliefs.annotate)

    @property
    def hole_beliefs(self) -> HoleBeliefs:
        """The hole beliefs (always set once the context is built)."""
        if self.beliefs is None:
            raise RuntimeError("context without hole beliefs")
        return self.beliefs


def context_from(kwargs: dict[str, Any], behaviour_name: str) -> Context:
    """Extracts the context from ``setup(**kwargs)``.

    Args:
        kwargs: Keyword arguments given to ``setup``.
        behaviour_name: Name of the behaviour asking, for the error message.

    Returns:
        The context.

    Raises:
        KeyError: If the tree was set up without ``context=``.
    """
    context = kwargs.get("context")
    if not isinstance(context, Context):
        raise KeyError(f"{behaviour_name}: setup() needs context=Context(...)")
    return context
