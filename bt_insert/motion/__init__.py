"""Motion: fixed-cycle control loop and the ruckig-based primitives."""
