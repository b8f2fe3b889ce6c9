"""Records every segmenter returns (Mask R-CNN and geometric alike)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from shapely.geometry import Polygon

from questmaps.raster.grid import GridSpec, Raster


@dataclass
class RoomInstance:
    """A predicted room.

    mask: bool (H, W) on the raster grid; each cell belongs to at most one room.
    polygon: simplified outline in world XY metres (from ``mask`` through the grid).
    score: confidence in [0, 1].
    """

    room_id: int
    level: int
    mask: np.ndarray
    polygon: Polygon
    score: float


@dataclass
class TransitionInstance:
    """A predicted transition (doorway / opening).

    room_a, room_b: the two rooms it joins (``room_id``), or None where fewer than two rooms touch it.
    """

    transition_id: int
    level: int
    mask: np.ndarray
    polygon: Polygon
    score: float
    room_a: int | None = None
    room_b: int | None = None


@dataclass
class Segmentation:
    """All instances found on one level's raster.

    method: e.g. "maskrcnn:compact:multi" or "geometric".
    notes: human-readable remarks about how the result was produced (e.g. the raster was rescaled
        or tiled to the model input size, the floor was empty, ...).
    """

    grid: GridSpec
    level: int
    rooms: list[RoomInstance] = field(default_factory=list)
    transitions: list[TransitionInstance] = field(default_factory=list)
    method: str = ""
    notes: list[str] = field(default_factory=list)


class Segmenter(Protocol):
    """What every segmenter is (built by ``questmaps.segment.build_segmenter``)."""

    def segment(self, raster: Raster) -> Segmentation:
        """Rooms and transitions of one level's raster."""
        ...

    def describe(self) -> str:
        """One line saying what it is, e.g. ``geometric (no model)``."""
        ...
