"""ridewatch service: HTTP API, SQL storage, analysis worker, jobs and CLI."""
