"""questmaps.label."""
