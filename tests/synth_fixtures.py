"""Tiny hand-built houses for tests: two box rooms joined by a doorway with a lintel.

Layout (world metres, z up, one storey, floor z = 0, ceiling z = 2.6)::

    y=3.3 +------------------+--------------+
          |                  |              |
          |   room 0         d   room 1     |     d = doorway in the middle wall,
          |   bedroom  [T]   d   kitchen    |         x in [4.0, 4.15], y in [1.2, 2.1],
          |                  |              |         2.1 m high, lintel above
    y=0.0 +------------------+--------------+
        x=0.0              x=4.0 x=4.15      x=7.15

Interior of room 0: x in [0, 4], y in [0, 3.3]; room 1: x in [4.15, 7.15], y in [0, 3.3].
Outer walls are 0.15 m thick, outside those rectangles. [T] is a table (furniture box) in room 0.
One scanner per room at 1.5 m height.
"""

from __future__ import annotations

import numpy as np
from shapely.geometry import box as shapely_box

from questmaps.scene import Level, ObjectGT, RoomGT, Scene, TransitionGT
from questmaps.synth.house import SURFACE_CLASSES, House

WALL = 0.15
HEIGHT = 2.6
DOOR_Y = (1.2, 2.1)
DOOR_TOP = 2.1
ROOM0 = (0.0, 0.0, 4.0, 3.3)  # xmin, ymin, xmax, ymax (interior)
ROOM1 = (4.15, 0.0, 7.15, 3.3)
TABLE_CENTER = (1.2, 2.2, 0.375)
TABLE_HALF = (0.6, 0.4, 0.375)
SCANNERS = ((2.6, 1.2, 1.5), (5.6, 1.6, 1.5))

# The 12 triangles of an axis-aligned box over its 8 corners (corner i has bits x, y, z).
_BOX_TRIANGLES = np.array(
    [
        [0, 2, 1],
        [1, 2, 3],  # z-
        [4, 5, 6],
        [5, 7, 6],  # z+
        [0, 1, 4],
        [1, 5, 4],  # y-
        [2, 6, 3],
        [3, 6, 7],  # y+
        [0, 4, 2],
        [2, 4, 6],  # x-
        [1, 3, 5],
        [3, 7, 5],  # x+
    ],
    dtype=np.int32,
)


def _box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> np.ndarray:
    """The 8 corners (8, 3) of the box [lo, hi]; corner i takes hi on axis k where bit k is set."""
    return np.array(
        [[(hi if (i >> k) & 1 else lo)[k] for k in range(3)] for i in range(8)], dtype=np.float32
    )


def _quad(x0: float, y0: float, x1: float, y1: float, z: float) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[x0, y0, z], [x1, y0, z], [x0, y1, z], [x1, y1, z]], np.float32)
    return v, np.array([[0, 1, 2], [1, 3, 2]], np.int32)


class _MeshBuilder:
    def __init__(self) -> None:
        self.vertices: list[np.ndarray] = []
        self.triangles: list[np.ndarray] = []
        self.cls: list[np.ndarray] = []
        self.room: list[np.ndarray] = []
        self._n = 0

    def add(self, v: np.ndarray, t: np.ndarray, cls: str, room: int) -> None:
        self.vertices.append(v)
        self.triangles.append(t + self._n)
        self.cls.append(np.full(len(t), SURFACE_CLASSES[cls], np.uint8))
        self.room.append(np.full(len(t), room, np.int32))
        self._n += len(v)

    def add_box(self, lo, hi, cls: str, room: int = -1) -> None:
        self.add(_box(lo, hi), _BOX_TRIANGLES, cls, room)


def two_room_house(*, door_kind: str = "opening") -> House:
    """Two box rooms (bedroom, kitchen) joined by one doorway with a lintel; see module docstring.

    door_kind: ``"opening"`` (empty doorway) or ``"door_closed"`` (a door leaf fills the opening,
    so each room sees only itself).
    """
    if door_kind not in ("opening", "door_closed"):
        raise ValueError(f"door_kind must be 'opening' or 'door_closed', got {door_kind!r}")
    m = _MeshBuilder()
    x0, x1, x2, x3 = ROOM0[0], ROOM0[2], ROOM1[0], ROOM1[2]
    y0, y1 = ROOM0[1], ROOM0[3]
    # Floor and ceiling: one quad per room interior, plus the doorway strip (belongs to no room).
    for room_id, (ax, ay, bx, by) in enumerate((ROOM0, ROOM1)):
        m.add(*_quad(ax, ay, bx, by, 0.0), "floor", room_id)
        m.add(*_quad(ax, ay, bx, by, HEIGHT), "ceiling", room_id)
    m.add(*_quad(x1, DOOR_Y[0], x2, DOOR_Y[1], 0.0), "floor", -1)
    # Outer walls (boxes around both rooms) and the middle wall with its doorway and lintel.
    m.add_box((x0 - WALL, y0 - WALL, 0), (x3 + WALL, y0, HEIGHT), "wall")
    m.add_box((x0 - WALL, y1, 0), (x3 + WALL, y1 + WALL, HEIGHT), "wall")
    m.add_box((x0 - WALL, y0, 0), (x0, y1, HEIGHT), "wall")
    m.add_box((x3, y0, 0), (x3 + WALL, y1, HEIGHT), "wall")
    m.add_box((x1, y0, 0), (x2, DOOR_Y[0], HEIGHT), "wall")
    m.add_box((x1, DOOR_Y[1], 0), (x2, y1, HEIGHT), "wall")
    m.add_box((x1, DOOR_Y[0], DOOR_TOP), (x2, DOOR_Y[1], HEIGHT), "wall")
    if door_kind == "door_closed":
        mid = 0.5 * (x1 + x2)
        m.add_box((mid - 0.02, DOOR_Y[0], 0.0), (mid + 0.02, DOOR_Y[1], DOOR_TOP), "door_leaf")
    lo = tuple(c - h for c, h in zip(TABLE_CENTER, TABLE_HALF))
    hi = tuple(c + h for c, h in zip(TABLE_CENTER, TABLE_HALF))
    m.add_box(lo, hi, "furniture", 0)

    rooms = [
        RoomGT(0, 0, "bedroom", shapely_box(*ROOM0)),
        RoomGT(1, 0, "kitchen", shapely_box(*ROOM1)),
    ]
    transitions = [
        TransitionGT(
            0,
            0,
            shapely_box(x1, DOOR_Y[0], x2, DOOR_Y[1]),
            0,
            1,
            kind="door_closed" if door_kind == "door_closed" else "opening",
            has_lintel=True,
        )
    ]
    objects = [
        ObjectGT(
            0, 0, 0, "table", np.array(TABLE_CENTER, np.float64), np.eye(3), np.array(TABLE_HALF)
        )
    ]
    return House(
        vertices=np.concatenate(m.vertices).astype(np.float32),
        triangles=np.concatenate(m.triangles).astype(np.int32),
        triangle_class=np.concatenate(m.cls),
        triangle_room=np.concatenate(m.room),
        scanner_positions=np.array(SCANNERS, np.float32),
        scanner_rooms=np.array([0, 1], np.int32),
        levels=[Level(0, 0.0, HEIGHT)],
        rooms=rooms,
        transitions=transitions,
        objects=objects,
        meta={
            "seed": 0,
            "style": {"name": "two_room_fixture"},
            "generator": "tests.synth_fixtures",
        },
    )


def two_room_scene(*, points_target: int = 60_000, seed: int = 0, **scan_kwargs) -> Scene:
    """``two_room_house()`` scanned by ``questmaps.synth.scan.scan_house`` (deterministic per seed).

    points_target: approximate number of points; scan_kwargs go to ``scan_house``.
    """
    from questmaps.synth.scan import scan_house

    house = two_room_house()
    points, colors = scan_house(
        house, rng=np.random.default_rng(seed), points_target=points_target, **scan_kwargs
    )
    return Scene(
        scene_id=f"two_room_{seed}",
        points=points,
        colors=colors,
        levels=list(house.levels),
        rooms=list(house.rooms),
        transitions=list(house.transitions),
        objects=list(house.objects),
        meta={"seed": seed, "style": house.meta["style"], "points_target": points_target},
    )
