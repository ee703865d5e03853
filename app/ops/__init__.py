"""Operations: JSON logs with request ids, Prometheus metrics, raw-data retention."""
