"""Identification, baseline and fault decisions (pure functions over arrays)."""
