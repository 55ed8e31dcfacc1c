"""Hardware drivers (installed as bt_insert.drivers); imported lazily by build_cell."""
