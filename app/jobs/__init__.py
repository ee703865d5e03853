"""Batch re-analysis of stored data: jobs, per-vehicle tasks, versions, switch-over.

``service`` holds the rules (plan, the per-vehicle task, switch-over, prune), ``executors`` runs
the tasks on a local process pool or a Dask cluster, ``endpoints`` the admin API,
``repository`` the SQL.
"""
