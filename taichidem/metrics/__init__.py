"""Bed-quality metrics: pure numpy functions on snapshots plus thin triggered operations."""
