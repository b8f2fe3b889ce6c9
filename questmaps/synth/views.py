"""Where a person scanning a room stands to film each of its objects.

After looking round a room, a person scanning it walks up to each piece of furniture and films it
from a few sides: from a distance at which it fills the view, from directions spread round it
(only the open sides of an object against a wall), at camera heights between knee-high and eye
level, the camera tilted toward the object. ``object_views`` plans those viewpoints for one room;
``questmaps.synth.walk.plan_walk`` strings them into the walk after the room's look-round.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from questmaps.scene import ObjectGT, RoomGT

_STAND_WALL_M = 0.3  # m, how close to a wall the scanning person stands
_STAND_OBJECT_M = 0.15  # m, ... and to furniture
_ANGLES = 24  # candidate directions round an object
_RINGS = (1.0, 0.75, 1.35, 1.8)  # candidate distances, times the preferred one
_MAX_PITCH = np.deg2rad(55.0)
_AIM_SIGMA = 0.05  # rad, how far from the object's centre the person aims
_FLAT_M = 0.05  # m, objects lower than this (rugs) are stood on


@dataclass(frozen=True)
class ObjectView:
    """One viewpoint: camera centre (3,) world m, yaw/pitch rad (as ``CameraPose``), the object."""

    position: np.ndarray
    yaw: float
    pitch: float
    object_id: int


def footprint(o: ObjectGT) -> Polygon:
    """The object's box footprint in world XY."""
    signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
    axes = np.asarray(o.rotation, float)[:2, :2]
    corners = np.asarray(o.center, float)[:2] + (signs * np.asarray(o.half_extents)[:2]) @ axes.T
    return Polygon(corners)


def _z_half(o: ObjectGT) -> float:
    return float(np.abs(np.asarray(o.rotation, float)[2]) @ np.asarray(o.half_extents, float))


def standing_area(room: RoomGT, objects: list[ObjectGT],
                  obstacles: shapely.Geometry | None = None) -> shapely.Geometry:
    """Where the scanning person may stand in ``room`` (clear of walls, furniture, door leaves)."""
    area = room.polygon.buffer(-_STAND_WALL_M)
    feet = [footprint(o).buffer(_STAND_OBJECT_M) for o in objects
            if o.room_id == room.room_id and 2.0 * _z_half(o) > _FLAT_M]
    if obstacles is not None and not obstacles.is_empty:
        feet.append(obstacles.buffer(_STAND_OBJECT_M))
    return area.difference(shapely.union_all(feet)) if feet else area


def object_views(
    room: RoomGT,
    objects: list[ObjectGT],
    *,
    views: int,
    floor_z: float,
    height_range_m: tuple[float, float],
    rng: np.random.Generator,
    obstacles: shapely.Geometry | None = None,
) -> list[ObjectView]:
    """Up to ``views`` viewpoints per object of ``room``, spread round it, in object order.

    The preferred distance grows with the object's size (so it fills about the view); candidate
    points on three rings round the object are kept where the person can stand, unblocked sight
    lines first (another object blocks when its footprint crosses the line, it rises above the
    target's centre and does not touch the target's footprint: a cushion on a sofa does not).
    Views are chosen farthest apart in direction (where one side only is open, at other
    distances); camera heights are spread over
    ``height_range_m`` (above ``floor_z``), one stratum per view.
    """
    mine = [o for o in objects if o.room_id == room.room_id]
    if views < 1 or not mine:
        return []
    stand = standing_area(room, objects, obstacles)
    if stand.is_empty or stand.area < 1e-3:
        return []
    feet = [footprint(o) for o in mine]
    tops = np.array([float(o.center[2]) + _z_half(o) for o in mine])
    lo, hi = height_range_m
    out: list[ObjectView] = []
    angles = 2.0 * np.pi * np.arange(_ANGLES) / _ANGLES
    for i, o in enumerate(mine):
        c = np.asarray(o.center, float)
        ext = 2.0 * np.asarray(o.half_extents, float)
        size = max(float(np.hypot(ext[0], ext[1])), 2.0 * _z_half(o))
        d0 = float(np.clip(0.5 + 0.9 * size, 0.9, 2.6))
        cand, ring = [], []
        for r in _RINGS:
            cand.append(c[:2] + d0 * r * np.c_[np.cos(angles), np.sin(angles)])
            ring.append(np.full(_ANGLES, r))
        cand, ring = np.concatenate(cand), np.concatenate(ring)
        ok = shapely.contains_xy(stand, cand[:, 0], cand[:, 1])
        if not ok.any():
            continue
        cand, ring = cand[ok], ring[ok]
        lines = shapely.linestrings(np.stack([cand, np.repeat(c[None, :2], len(cand), 0)], 1))
        blocked = np.zeros(len(cand), bool)
        for j, (fp, top) in enumerate(zip(feet, tops)):
            if j != i and top > c[2] and not fp.intersects(feet[i]):
                blocked |= shapely.intersects(lines, fp)
        direction = np.arctan2(cand[:, 1] - c[1], cand[:, 0] - c[0])
        cost = np.abs(np.log(ring)) + 4.0 * blocked  # near the preferred ring, in sight
        chosen = [int(np.argmin(cost + rng.uniform(0.0, 0.1, len(cost))))]
        while len(chosen) < min(views, len(cand)):  # new directions first, else new distances
            gap = np.min(np.abs(np.angle(np.exp(1j * (direction[:, None] - direction[chosen][None])))),
                         axis=1)
            step = np.min(np.abs(np.log(ring[:, None] / ring[chosen][None])), axis=1)
            gain = gap + 0.5 * step - 0.5 * cost
            gain[chosen] = -np.inf
            chosen.append(int(np.argmax(gain)))
        strata = (rng.permutation(len(chosen)) + rng.uniform(0.0, 1.0, len(chosen))) / len(chosen)
        for k, s in zip(chosen, strata):
            p = np.r_[cand[k], floor_z + lo + (hi - lo) * s]
            aim = c - p
            yaw = float(np.arctan2(aim[1], aim[0]) + rng.normal(0.0, _AIM_SIGMA))
            pitch = float(np.clip(np.arctan2(aim[2], np.hypot(aim[0], aim[1]))
                                  + rng.normal(0.0, _AIM_SIGMA), -_MAX_PITCH, _MAX_PITCH))
            out.append(ObjectView(position=p, yaw=yaw, pitch=pitch, object_id=o.object_id))
    return out


def tour(views: list[ObjectView], start: np.ndarray) -> list[ObjectView]:
    """``views`` in the order a person walks them: always the nearest one next, from ``start``."""
    left = list(views)
    here = np.asarray(start, float)[:2]
    order = []
    while left:
        k = int(np.argmin([np.linalg.norm(v.position[:2] - here) for v in left]))
        v = left.pop(k)
        order.append(v)
        here = v.position[:2]
    return order

