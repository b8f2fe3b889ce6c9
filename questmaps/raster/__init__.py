"""The multi-channel raster of a level: {D, O_ceiling, O_floor} on a metric grid.

``grid`` holds the grid and one level's rasterisation (``GridSpec``, ``Raster``, ``rasterize``,
save/load); ``scenes`` turns a whole scene (its levels) or a folder of scene folders into rasters.
"""

from questmaps.raster.grid import (
    CHANNELS,
    RASTER_SCHEMA_VERSION,
    GridSpec,
    Raster,
    fit_grid,
    load_raster,
    rasterize,
    save_raster,
)
from questmaps.raster.scenes import rasterize_dataset, rasterize_scene

__all__ = [
    "CHANNELS",
    "RASTER_SCHEMA_VERSION",
    "GridSpec",
    "Raster",
    "fit_grid",
    "load_raster",
    "rasterize",
    "rasterize_dataset",
    "rasterize_scene",
    "save_raster",
]
