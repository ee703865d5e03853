"""Alembic migrations of the ridewatch database (run with ``ridewatch db upgrade``)."""
