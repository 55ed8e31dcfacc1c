"""py_trees behaviours of the insertion executive."""
