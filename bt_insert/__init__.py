"""bt_insert: a behaviour-tree task executive for zero-shot peg-in-hole insertion."""

__version__ = "0.1.0"
