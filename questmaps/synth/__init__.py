"""Procedural scanned houses: layout, furnishing, mesh, scan simulation (ray casting), ground truth."""
