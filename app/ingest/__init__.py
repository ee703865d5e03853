"""Batch upload of the gateway protocol: parse, validate, convert, deduplicate, store."""
