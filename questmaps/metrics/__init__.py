"""questmaps.metrics."""
