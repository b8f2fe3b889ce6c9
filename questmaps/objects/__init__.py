"""questmaps.objects."""
