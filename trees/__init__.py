"""Tree assemblies (installed as bt_insert.trees)."""
