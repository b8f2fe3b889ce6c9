"""Scanner stations (tripod positions) per room: how many, and where in the free floor space.

Real survey crews place one station in a small room and several in large or L-shaped rooms, spread
out, and never inside furniture. ``place_scanners`` re-plans a house's stations to a drawn count
per room, keeping the builder's stations first and adding spread-out ones in free space.

A crew also plans for line of sight: a long corridor that turns a corner, or the ring of a corridor
around a courtyard, is not surveyed from two tripods, whatever its area. With ``coverage`` > 0,
stations are added to a room until that share of its floor lies within ``max_range`` and in
direct sight (walls only; furniture is left out of the sight test) of one of them: each added
station is the free position that sees the most of the floor not seen yet. A convex room that
its stations already see whole, the common case, keeps its drawn stations unchanged. These
positions come from a fixed grid, so they draw nothing from the random stream. The generator's
default (``synth.difficulty.station_coverage`` 0.9 within ``station_sight_m`` 6 m) plans so; a
room left without a station (``unscanned_room_share``) stays unscanned.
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
    coverage: float = 0.0,
    max_range: float = 20.0,
    max_per_room: int = 12,
) -> House:
    """A copy of ``house`` whose stations are re-planned room by room.

    Each room draws a station count uniformly in ``per_room`` (inclusive), plus one if its floor
    area exceeds ``big_room_m2`` (m^2). The builder's stations in the room are kept first (in
    order), missing ones are added at free positions (``wall_clearance`` m from walls,
    ``object_clearance`` m from object footprints) as far as possible from the others, at
    ``height`` (m, uniform) above the room's level floor. Rooms without free space keep what they
    have. ``coverage``, ``max_range`` (m), ``max_per_room``: stations added for line of sight (see
    the module doc; 0 adds none). Returns a new House (``scanner_positions`` float32 (S, 3),
    ``scanner_rooms`` int32 (S,)).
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
        if missing <= 0 and coverage <= 0:
            continue
        obstacles = [
            _footprint(o.center, o.rotation, o.half_extents).buffer(object_clearance)
            for o in house.objects
            if o.room_id == room.room_id
        ]
        free = _free_space(room.polygon, obstacles, wall_clearance)
        if free.is_empty:
            continue
        z0 = floor_z.get(room.level, 0.0)
        picked: list[np.ndarray] = []
        if missing > 0:
            x0, y0, x1, y1 = free.bounds
            cands = np.column_stack(
                [rng.uniform(x0, x1, _CANDIDATES), rng.uniform(y0, y1, _CANDIDATES)]
            )
            cands = cands[shapely.contains_xy(free, cands[:, 0], cands[:, 1])]
            picked = _spread_pick(cands, [p[:2].astype(np.float64) for p in have], missing, rng)
            for xy in picked:
                positions.append(np.array([xy[0], xy[1], z0 + rng.uniform(*height)], np.float32))
                rooms.append(room.room_id)
        if coverage > 0:
            seen_from = [p[:2].astype(np.float64) for p in have] + [np.asarray(xy, np.float64) for xy in picked]
            extra = sight_stations(room.polygon, free, seen_from, coverage=coverage, max_range=max_range,
                                   limit=max(max_per_room - len(seen_from), 0))
            for xy in extra:
                positions.append(np.array([xy[0], xy[1], z0 + 0.5 * (height[0] + height[1])], np.float32))
                rooms.append(room.room_id)
    return dataclasses.replace(
        house,
        scanner_positions=np.array(positions, np.float32).reshape(-1, 3),
        scanner_rooms=np.array(rooms, np.int32),
    )


def _grid_in(polygon: Polygon, spacing: float, limit: int) -> np.ndarray:
    """(M, 2) points of a square grid inside ``polygon``, the spacing widened until M <= limit."""
    x0, y0, x1, y1 = polygon.bounds
    spacing = max(spacing, np.sqrt(max(polygon.area, 1e-9) / limit))
    while True:
        xs = np.arange(x0 + spacing / 2, x1, spacing)
        ys = np.arange(y0 + spacing / 2, y1, spacing)
        gx, gy = np.meshgrid(xs, ys)
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        pts = pts[shapely.contains_xy(polygon, pts[:, 0], pts[:, 1])]
        if len(pts) <= limit:
            return pts
        spacing *= 1.25


def _sight(polygon: Polygon, origins: np.ndarray, targets: np.ndarray, max_range: float) -> np.ndarray:
    """bool (len(origins), len(targets)): the segment from each origin to each target lies in
    ``polygon`` (the room's floor outline: nothing but walls blocks it) and is at most
    ``max_range`` long."""
    if len(origins) == 0 or len(targets) == 0:
        return np.zeros((len(origins), len(targets)), bool)
    d = np.linalg.norm(origins[:, None, :] - targets[None, :, :], axis=2)
    out = d <= max_range
    i, j = np.nonzero(out)
    if len(i):
        lines = shapely.linestrings(np.stack([origins[i], targets[j]], axis=1))
        out[i, j] = shapely.covers(polygon, lines)
    return out


def sight_stations(
    polygon: Polygon, free: Polygon, stations: list[np.ndarray], *, coverage: float,
    max_range: float, limit: int, sample_m: float = 0.6, candidate_m: float = 1.0,
) -> list[np.ndarray]:
    """Stations (x, y) to add so that ``coverage`` of the room's floor is seen (module doc).

    polygon: the room's floor outline; free: where a tripod may stand; stations: the room's
    stations so far. The floor is sampled on a ``sample_m`` grid and the tripod positions on a
    ``candidate_m`` grid (both widened on very large rooms); deterministic. At most ``limit``."""
    if limit <= 0:
        return []
    inner = polygon.buffer(-0.1)
    if inner.is_empty:
        return []
    samples = _grid_in(inner, sample_m, 600)
    if len(samples) == 0:
        return []
    shapely.prepare(polygon)
    origins = np.asarray(stations, np.float64).reshape(-1, 2)
    # A convex room within range of a station is seen whole: the common case costs no sight test.
    if len(origins) and polygon.convex_hull.area <= polygon.area * 1.001:
        near = np.linalg.norm(samples[:, None, :] - origins[None, :, :], axis=2).min(axis=1) <= max_range
        if near.mean() >= coverage:
            return []
    seen = _sight(polygon, origins, samples, max_range).any(axis=0)
    if seen.mean() >= coverage:
        return []
    cands = _grid_in(free, candidate_m, 250)
    if len(cands) == 0:
        return []
    sees = _sight(polygon, cands, samples, max_range)
    added: list[np.ndarray] = []
    while seen.mean() < coverage and len(added) < limit:
        gain = (sees & ~seen).sum(axis=1)
        best = int(np.argmax(gain))
        if gain[best] == 0:
            break
        added.append(cands[best])
        seen |= sees[best]
    return added
