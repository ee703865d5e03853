"""Cross-cutting service parts: settings, database, errors, security, rate limiting."""
