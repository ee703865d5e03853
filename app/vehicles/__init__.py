"""Vehicle registration: profile, parameter overrides, sensor nodes and their calibration."""
