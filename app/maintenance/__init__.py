"""Maintenance events: work done on a vehicle, the faults it resolves, the baselines it resets."""
