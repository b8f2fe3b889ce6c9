"""The map of one scene: its inputs (``inputs``), the steps from scan to bundle (``map_scene``),
the bundle's cloud (``cloud``), progress bars and timings (``progress``), the run's summary."""

from questmaps.pipeline.map_scene import build_map, map_scene
from questmaps.pipeline.summary import MapSummary, summary_table

__all__ = ["MapSummary", "build_map", "map_scene", "summary_table"]
