"""The contract between the layout/furnishing half and the scanning half of the generator.

A ``House`` is the noiseless world model of one generated building: a triangle mesh of everything a
scanner can see, the ground truth, and where a tripod scanner would stand.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from questmaps.scene import Level, ObjectGT, RoomGT, TransitionGT


@dataclass
class House:
    """One generated building (world frame, metres, z up).

    vertices: float32 (V, 3) mesh vertices; triangles: int32 (T, 3) indices into ``vertices``.
    triangle_class: uint8 (T,) what each triangle is (see ``SURFACE_CLASSES``), used for colours
        and for scan-quality effects (e.g. ceiling holes remove ceiling triangles).
    triangle_room: int32 (T,) room_id whose interior the triangle belongs to, -1 for walls/exterior.
    scanner_positions: float32 (S, 3) tripod scanner centres (inside rooms, ~1.2-1.7 m above floor).
    scanner_rooms: int32 (S,) room_id each scanner stands in.
    levels / rooms / transitions / objects: ground truth (see ``questmaps.scene``).
    meta: the generator settings that produced it (JSON-serialisable), incl. the seed and a
        ``style`` dict (footprint shape, rotation, wall style, ...).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    triangle_class: np.ndarray
    triangle_room: np.ndarray
    scanner_positions: np.ndarray
    scanner_rooms: np.ndarray
    levels: list[Level]
    rooms: list[RoomGT]
    transitions: list[TransitionGT]
    objects: list[ObjectGT]
    meta: dict = field(default_factory=dict)


# Values of House.triangle_class.
SURFACE_CLASSES: dict[str, int] = {
    "floor": 0,
    "ceiling": 1,
    "wall": 2,
    "door_leaf": 3,
    "window": 4,
    "furniture": 5,
    "stairs": 6,
}
