"""Accuracy metrics and reports (offline only)."""
