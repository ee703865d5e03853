"""Dashboard queries: fleet overview, faults across the fleet, fault detail and actions, trends,
data coverage (reader role; acknowledge/resolve admin).

Importing the package attaches :mod:`app.dashboard.models` (the fault-action log and the indexes
that serve these queries) to the service's metadata.
"""

from app.dashboard import models as models  # noqa: F401  (registers tables and indexes)
