"""Physics of the 7-DOF full-vehicle ride model (pure: numpy/scipy, no I/O)."""
