"""The map in memory: rooms, doorways, objects, rasters and the stored cloud of one scene.

``questmaps.topomap.bundle`` writes and reads it; ``graph`` and ``query`` work on it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from shapely.geometry import Polygon

from questmaps.objects.table import ObjectsTable
from questmaps.raster.grid import Raster
from questmaps.scene import Level


@dataclass
class MapRoom:
    """One room of the map.

    polygon: floor outline, world XY metres. label: a ``ROOM_LABELS`` name or "unlabeled".
    label_score: the labeler's confidence in [0, 1], NaN when unlabeled.
    embedding: float32 (D,) unit-norm room embedding, or None when the room holds no objects.
    seg_score: the segmenter's confidence in [0, 1].
    """

    room_id: int
    level: int
    polygon: Polygon
    label: str = "unlabeled"
    label_score: float = float("nan")
    embedding: np.ndarray | None = None
    seg_score: float = 1.0
    num_objects: int = 0

    @property
    def area_m2(self) -> float:
        return float(self.polygon.area)


@dataclass
class MapTransition:
    """A doorway between ``room_a`` and ``room_b`` (None where fewer than two rooms touch it)."""

    transition_id: int
    level: int
    polygon: Polygon
    room_a: int | None
    room_b: int | None
    score: float = 1.0


@dataclass
class MapBundle:
    """A queryable map in memory (see the module docstring for the folder layout).

    objects: the objects table, ``frame.room_id`` filled with the assigned room.
    rasters: one per level. points / point_rooms / point_colors: the downsampled cloud (float32
    (M, 3) metres, int32 (M,), uint8 (M, 3) or None); points may be None (not stored).
    embedder / embedding_dim: the embedding space of room and object embeddings ("" / 0: none).
    meta: segmenter, labeler, timings_s, notes, source and other JSON-serialisable facts.
    """

    scene_id: str
    levels: list[Level]
    rooms: list[MapRoom]
    transitions: list[MapTransition]
    objects: ObjectsTable
    rasters: list[Raster] = field(default_factory=list)
    embedder: str = ""
    embedding_dim: int = 0
    points: np.ndarray | None = None
    point_rooms: np.ndarray | None = None
    point_colors: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def room(self, room_id: int) -> MapRoom:
        for r in self.rooms:
            if r.room_id == room_id:
                return r
        raise KeyError(room_id)


def empty_objects(dim: int = 0, embedder: str = "") -> ObjectsTable:
    """An objects table with no rows (embedding width ``max(dim, 1)``)."""
    frame = pd.DataFrame(
        {
            "object_id": pd.Series([], dtype="int32"),
            "room_id": pd.Series([], dtype="int32"),
            "level": pd.Series([], dtype="int16"),
            "caption": pd.Series([], dtype="object"),
        }
    )
    return ObjectsTable(
        frame, np.zeros((0, 3), np.float32), np.zeros((0, max(dim, 1)), np.float32), embedder
    )
