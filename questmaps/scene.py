"""Typed in-memory records for a scanned indoor scene.

Units and frames (everywhere in questmaps): metres, right-handed world frame, z up.
Polygons are shapely geometries in world XY metres. Point clouds are float32 (N, 3).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from shapely.geometry import Polygon

TransitionKind = Literal["door_open", "door_closed", "opening", "stairs"]


@dataclass(frozen=True)
class Level:
    """One storey.

    index: 0 for the lowest storey.
    floor_z: floor height (m, world z).
    ceiling_z: ceiling height (m), or None when the scan shows no ceiling.
    """

    index: int
    floor_z: float
    ceiling_z: float | None

    @property
    def height(self) -> float | None:
        """h = ceiling - floor (m), or None without a ceiling."""
        return None if self.ceiling_z is None else self.ceiling_z - self.floor_z


@dataclass(frozen=True)
class RoomGT:
    """A ground-truth room: a prism over ``polygon`` on ``level``.

    label: one of ``questmaps.label.room_types.ROOM_LABELS``, or ``"unlabeled"``.
    polygon: floor outline in world XY metres (interior, walls excluded).
    """

    room_id: int
    level: int
    label: str
    polygon: Polygon


@dataclass(frozen=True)
class TransitionGT:
    """A ground-truth transition (doorway, opening, stair connection) joining two rooms.

    polygon: the doorway region in world XY metres: the opening's width along the wall by the wall
        thickness plus a threshold margin into both rooms (0.15 m in the synthetic benchmark).
    room_a, room_b: the ``room_id`` of the two rooms it joins (room_a < room_b).
    kind: door_open (leaf swung open), door_closed (leaf in the opening), opening (no door leaf),
        stairs (a vertical connection between levels).
    has_lintel: wall above the opening below the ceiling (what the ceiling slice sees).
    """

    transition_id: int
    level: int
    polygon: Polygon
    room_a: int
    room_b: int
    kind: TransitionKind = "door_open"
    has_lintel: bool = True


@dataclass(frozen=True)
class ObjectGT:
    """A ground-truth object instance with an oriented box.

    center: (3,) float, box centre in world metres.
    rotation: (3, 3) float, columns are the box axes in the world frame.
    half_extents: (3,) float, half sizes (m) along the box axes.
    room_id: the room that holds the object (-1 if none).
    """

    object_id: int
    room_id: int
    level: int
    category: str
    center: np.ndarray
    rotation: np.ndarray
    half_extents: np.ndarray


@dataclass
class Scene:
    """A scanned scene with optional ground truth.

    points: float32 (N, 3) metres, world frame, z up.
    colors: uint8 (N, 3) RGB or None.
    levels: storeys, lowest first (may be empty until estimated).
    rooms / transitions / objects: ground truth, empty lists when unknown.
    meta: free JSON-serialisable information (generator settings, source file, split, ...).
    """

    scene_id: str
    points: np.ndarray
    colors: np.ndarray | None = None
    levels: list[Level] = field(default_factory=list)
    rooms: list[RoomGT] = field(default_factory=list)
    transitions: list[TransitionGT] = field(default_factory=list)
    objects: list[ObjectGT] = field(default_factory=list)
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got {self.points.shape}")
        if self.points.dtype != np.float32:
            self.points = self.points.astype(np.float32)
        if self.colors is not None and self.colors.shape != self.points.shape:
            raise ValueError(f"colors {self.colors.shape} do not match points {self.points.shape}")

    def room(self, room_id: int) -> RoomGT:
        for r in self.rooms:
            if r.room_id == room_id:
                return r
        raise KeyError(room_id)
