"""Pictures of questmaps records (raster previews, ...)."""
