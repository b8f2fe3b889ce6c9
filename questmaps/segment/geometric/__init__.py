"""The training-free geometric segmenter: wall bands from the occupancy slices (``channels``),
rooms split at narrow necks (``necks``), rooms and doorways (``segmenter``)."""

from questmaps.segment.geometric.segmenter import (
    GeometricSegmenter,
    doorway_region,
    geometric_segment,
)

__all__ = ["GeometricSegmenter", "doorway_region", "geometric_segment"]
