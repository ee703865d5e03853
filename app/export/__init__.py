"""Export of a vehicle's stored data over a data-time range: samples in long form, analysis
windows and faults, streamed as CSV or Parquet (:mod:`app.export.service`)."""
