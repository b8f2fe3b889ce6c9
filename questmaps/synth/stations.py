"""Scanner stations (tripod positions) per room: how many, and where in the free floor space.

Real survey crews place one station in a small room and several in large or L-shaped rooms, spread
out, and never inside furniture. ``place_scanners`` re-plans a house's stations to a drawn count
per room, keeping the builder's stations first and adding spread-out ones in free space.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import shapely
from shapely.geometry import Polygon

from questmaps.errors import InputError
from questmaps.synth.house import House

_CANDIDATES = 256  # random candidate positions per room


def _footprint(center: np.ndarray, rotation: np.ndarray, half: np.ndarray) -> Polygon:
    """XY footprint (shapely Polygon) of an oriented 3D box."""
    axes = np.asarray(rotation, np.float64)[:2, :2] * np.asarray(half, np.float64)[:2]
    c = np.asarray(center, np.float64)[:2]
    signs = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], np.float64)
    return shapely.convex_hull(shapely.multipoints(c + signs @ axes.T))


def _free_space(polygon: Polygon, obstacles: list[Polygon], wall_clearance: float) -> Polygon:
    free = polygon.buffer(-wall_clearance)
    if obstacles and not free.is_empty:
        free = free.difference(shapely.union_all(obstacles))
    return free


def _spread_pick(
    cands: np.ndarray, taken: list[np.ndarray], k: int, rng: np.random.Generator
) -> list[np.ndarray]:
    """Pick ``k`` of the (M, 2) candidates, each as far as possible from the stations so far."""
    out: list[np.ndarray] = []
    for _ in range(k):
        if len(cands) == 0:
            break
        if taken or out:
            ref = np.array(taken + out)
            dist = np.min(np.linalg.norm(cands[:, None, :] - ref[None, :, :], axis=2), axis=1)
            best = int(np.argmax(dist))
        else:
            best = int(rng.integers(len(cands)))
        out.append(cands[best])
        cands = np.delete(cands, best, axis=0)
    return out


def place_scanners(
    house: House,
    *,
    rng: np.random.Generator,
    per_room: tuple[int, int] = (1, 2),
    big_room_m2: float = 40.0,
    height: tuple[float, float] = (1.2, 1.7),
    wall_clearance: float = 0.35,
    object_clearance: float = 0.25,
) -> House:
    """A copy of ``house`` whose stations are re-planned room by room.

    Each room draws a station count uniformly in ``per_room`` (inclusive), plus one if its floor
    area exceeds ``big_room_m2`` (m^2). The builder's stations in the room are kept first (in
    order), missing ones are added at free positions (``wall_clearance`` m from walls,
    ``object_clearance`` m from object footprints) as far as possible from the others, at
    ``height`` (m, uniform) above the room's level floor. Rooms without free space keep what they
    have. Returns a new House (``scanner_positions`` float32 (S, 3), ``scanner_rooms`` int32 (S,)).
    """
    lo, hi = int(per_room[0]), int(per_room[1])
    if lo < 0 or hi < lo:
        raise InputError(f"per_room must be (lo, hi) with 0 <= lo <= hi, got {per_room}")
    floor_z = {lv.index: lv.floor_z for lv in house.levels}
    positions: list[np.ndarray] = []
    rooms: list[int] = []
    old_pos = np.asarray(house.scanner_positions, np.float32).reshape(-1, 3)
    old_rooms = np.asarray(house.scanner_rooms, np.int64).reshape(-1)
    for room in house.rooms:
        want = int(rng.integers(lo, hi + 1)) + int(room.polygon.area > big_room_m2)
        have = [p for p, r in zip(old_pos, old_rooms) if r == room.room_id][:want]
        positions += have
        rooms += [room.room_id] * len(have)
        missing = want - len(have)
        if missing <= 0:
            continue
        obstacles = [
            _footprint(o.center, o.rotation, o.half_extents).buffer(object_clearance)
            for o in house.objects
            if o.room_id == room.room_id
        ]
        free = _free_space(room.polygon, obstacles, wall_clearance)
        if free.is_empty:
            continue
        x0, y0, x1, y1 = free.bounds
        cands = np.column_stack(
            [rng.uniform(x0, x1, _CANDIDATES), rng.uniform(y0, y1, _CANDIDATES)]
        )
        cands = cands[shapely.contains_xy(free, cands[:, 0], cands[:, 1])]
        picked = _spread_pick(cands, [p[:2].astype(np.float64) for p in have], missing, rng)
        z0 = floor_z.get(room.level, 0.0)
        for xy in picked:
            positions.append(np.array([xy[0], xy[1], z0 + rng.uniform(*height)], np.float32))
            rooms.append(room.room_id)
    return dataclasses.replace(
        house,
        scanner_positions=np.array(positions, np.float32).reshape(-1, 3),
        scanner_rooms=np.array(rooms, np.int32),
    )
