"""Read-only access for teams that bring their own Grafana: the report views and a role.

Migrations 0003 and 0008 (``report_annotations``: maintenance events with the ``time``,
``text`` and ``tags`` columns of Grafana's SQL annotation queries) create the views
(:data:`REPORT_VIEWS`). On PostgreSQL a view reads its tables
with its owner's rights, so a role granted SELECT on the views alone sees those columns and
nothing else (no credentials, no raw samples). ``READONLY_ROLE_SQL`` creates such a role; run it
as the database owner with the names and the password filled in::

    psql -d ridewatch -v ON_ERROR_STOP=1 \\
         -c "$(python -c 'from app.dashboard.grafana import readonly_role_sql as s; \\
                          print(s("grafana_reader", "ridewatch", "CHANGE-ME"))')"
"""

from __future__ import annotations

REPORT_VIEWS = ("report_fleet_status", "report_faults", "report_windows",
                "report_coverage_daily", "report_annotations")

READONLY_ROLE_SQL = """\
CREATE ROLE {role} LOGIN PASSWORD '{password}';
ALTER ROLE {role} SET default_transaction_read_only = on;
GRANT CONNECT ON DATABASE {database} TO {role};
GRANT USAGE ON SCHEMA public TO {role};
GRANT SELECT ON {views} TO {role};
"""


def readonly_role_sql(role: str, database: str, password: str) -> str:
    """The statements creating a login role that may only SELECT from the report views."""
    for name, value in (("role", role), ("database", database)):
        if not value.replace("_", "").isalnum():
            raise ValueError(f"{name} must be an SQL identifier of letters, digits and _")
    return READONLY_ROLE_SQL.format(role=role, database=database,
                                    password=password.replace("'", "''"),
                                    views=", ".join(REPORT_VIEWS))
