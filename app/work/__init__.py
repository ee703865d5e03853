"""The analysis work queue: which vehicles have stored data not yet analysed.

One ``analysis_work`` row per vehicle. Ingestion enqueues in the batch's own
transaction (so stored data is never without its pending mark); the analysis
worker claims one vehicle at a time, analyses its pending data and completes
the claim. See :mod:`app.work.repository`.
"""
