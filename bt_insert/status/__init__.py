"""Tree status to files: snapshots, the JSONL tick log, renders and the overview picture.

* :mod:`bt_insert.status.snapshot`: the py_trees_js snapshot of a tree.
* :mod:`bt_insert.status.ticklog`: the tick log (keyframes plus deltas), writer and reader.
* :mod:`bt_insert.status.collapse`: the collapsed view (only the visited branches open).
* :mod:`bt_insert.status.render`: dot/svg/png and unicode text of a snapshot.
"""

from bt_insert.status.collapse import CollapsedTree, collapse_tree
from bt_insert.status.render import dot_graph, render_log, render_snapshot, text_tree
from bt_insert.status.snapshot import (
    STATUS_COLOURS,
    STATUS_SYMBOLS,
    TYPE_COLOURS,
    blackboard_access,
    snapshot,
    summarise,
)
from bt_insert.status.ticklog import (
    TickLog,
    apply_delta,
    encode_delta,
    iter_log,
    read_log,
    select_tick,
)

__all__ = [
    "STATUS_COLOURS",
    "STATUS_SYMBOLS",
    "TYPE_COLOURS",
    "CollapsedTree",
    "TickLog",
    "apply_delta",
    "blackboard_access",
    "collapse_tree",
    "dot_graph",
    "encode_delta",
    "iter_log",
    "read_log",
    "render_log",
    "render_snapshot",
    "select_tick",
    "snapshot",
    "summarise",
    "text_tree",
]
