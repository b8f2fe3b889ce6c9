"""The walker's standing points in a room with a hole (a ring corridor round a courtyard)."""

from __future__ import annotations

import shapely
from shapely.geometry import Polygon

from questmaps.scene import RoomGT
from questmaps.synth.walk import _clearest_spot


def test_clearest_spot_keeps_off_the_walls_round_a_hole():
    ring = Polygon([(0, 0), (10, 0), (10, 10), (0, 10)], [[(2, 2), (8, 2), (8, 8), (2, 8)]])
    room = RoomGT(room_id=0, level=0, label="hallway", polygon=ring)
    spot = _clearest_spot(room, [], None)
    p = shapely.Point(*spot)
    assert ring.contains(p)
    assert ring.boundary.distance(p) >= 0.9  # mid-corridor, not against the courtyard's wall
