"""Object -> room association (paper, Method B: a KD-tree over the room cells).

An object goes to the room whose floor polygon contains its centroid (XY); an object outside every
room (in a wall, a doorway, or a gap the segmenter left) goes to the room of the nearest room cell,
found with one ``scipy.spatial.cKDTree`` per level over the world XY centres of all room cells.
The paper queries every room's KD-tree and keeps the closest match; one tree over the cells of all
rooms, each cell tagged with its room, gives the same answer with a single query.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from questmaps.errors import InputError
from questmaps.scene import Level
from questmaps.segment.types import Segmentation

NO_ROOM = -1


@dataclass(frozen=True)
class Assignment:
    """Where each object went.

    room_id: int32 (n,) the room of each object, ``NO_ROOM`` (-1) when its level has no rooms or it
        lies farther than ``max_distance_m`` from every room cell.
    level: int16 (n,) the storey index each object was placed on.
    inside: bool (n,) True where the centroid lies inside the room's polygon, False where the
        KD-tree fallback decided.
    distance_m: float32 (n,) XY distance (m) to the assigned room: 0 inside, the distance to the
        nearest room cell centre otherwise, inf for ``NO_ROOM``.
    """

    room_id: np.ndarray
    level: np.ndarray
    inside: np.ndarray
    distance_m: np.ndarray


def object_levels(
    centroids: np.ndarray, levels: Sequence[Level], *, below_floor_m: float = 0.3
) -> np.ndarray:
    """int16 (n,): the storey of each centroid, the highest level whose floor lies below it.

    centroids: float (n, 3) world metres. A centroid up to ``below_floor_m`` under a floor (a rug, a
    noisy floor fit) still counts for that floor. Without levels every object is on level 0.
    """
    n = len(centroids)
    if not levels:
        return np.zeros(n, np.int16)
    order = sorted(levels, key=lambda lv: lv.floor_z)
    floors = np.array([lv.floor_z for lv in order], np.float64) - below_floor_m
    idx = np.searchsorted(floors, np.asarray(centroids, np.float64)[:, 2], side="right") - 1
    idx = np.clip(idx, 0, len(order) - 1)
    return np.array([order[i].index for i in idx], np.int16).reshape(n)


def assign_objects(
    centroids: np.ndarray,
    *,
    segmentations: Sequence[Segmentation],
    levels: Sequence[Level] = (),
    max_distance_m: float | None = None,
) -> Assignment:
    """Assign object centroids to the rooms of ``segmentations``.

    centroids: float (n, 3) object centroids, world metres (z picks the storey, ``object_levels``).
    segmentations: one per level (``Segmentation.level``); room ids must be unique across them.
    levels: the storeys, used to put each object on a level; with no levels, or only one
        segmentation, every object is matched against every room regardless of height.
    max_distance_m: objects farther than this (XY) from every room cell get ``NO_ROOM``; None keeps
        the paper's rule (always the nearest room).
    """
    centroids = np.asarray(centroids, np.float64)
    if centroids.size == 0:
        centroids = centroids.reshape(0, 3)
    if centroids.ndim != 2 or centroids.shape[1] != 3:
        raise InputError(
            f"object centroids must be (n, 3) world metres, got shape {centroids.shape}"
        )
    if not np.isfinite(centroids).all():
        raise InputError("object centroids hold NaN/inf")
    n = len(centroids)
    room_id = np.full(n, NO_ROOM, np.int32)
    inside = np.zeros(n, bool)
    dist = np.full(n, np.inf, np.float32)
    per_level = len(segmentations) > 1 and len(levels) > 0
    if per_level:
        lvl = object_levels(centroids, levels)
        groups: dict[int | None, list[Segmentation]] = {}
        for seg in segmentations:
            groups.setdefault(seg.level, []).append(seg)
    else:  # one storey, or no heights to tell storeys apart: every object sees every room
        lvl = np.full(n, segmentations[0].level if segmentations else 0, np.int16)
        groups = {None: list(segmentations)}

    for level_index, segs in groups.items():
        sel = np.flatnonzero(lvl == level_index) if per_level else np.arange(n)
        rooms = [r for s in segs for r in s.rooms if not r.polygon.is_empty]
        if sel.size == 0 or not rooms:
            continue
        xy = centroids[sel, :2]
        for room in rooms:  # point-in-polygon first: the segmenter's outline decides
            shapely.prepare(room.polygon)
            hit = shapely.contains_xy(room.polygon, xy[:, 0], xy[:, 1]) & ~inside[sel]
            room_id[sel[hit]] = room.room_id
            inside[sel[hit]] = True
            dist[sel[hit]] = 0.0
        rest = sel[~inside[sel]]
        if rest.size == 0:
            continue
        cells, owners = _room_cells(segs)
        if len(cells) == 0:
            continue
        from scipy.spatial import cKDTree  # only for objects outside every room (~1 s to import)

        d, k = cKDTree(cells).query(centroids[rest, :2], k=1)
        ok = np.ones(len(rest), bool) if max_distance_m is None else d <= max_distance_m
        room_id[rest[ok]] = owners[k[ok]]
        dist[rest[ok]] = d[ok]
    room_level = {r.room_id: s.level for s in segmentations for r in s.rooms}
    lvl = lvl.astype(np.int16)
    for i in np.flatnonzero(room_id != NO_ROOM):  # an object lives on its room's storey
        lvl[i] = room_level[int(room_id[i])]
    return Assignment(room_id=room_id, level=lvl, inside=inside, distance_m=dist)


def _room_cells(segs: Sequence[Segmentation]) -> tuple[np.ndarray, np.ndarray]:
    """World XY centres (m, (c, 2)) of every room cell on these segmentations and their room ids."""
    xy_parts, id_parts = [], []
    for seg in segs:
        xs, ys = seg.grid.cell_centers()
        for room in seg.rooms:
            rows, cols = np.nonzero(room.mask)
            if rows.size == 0:
                continue
            xy_parts.append(np.stack([xs[cols], ys[rows]], 1))
            id_parts.append(np.full(rows.size, room.room_id, np.int32))
    if not xy_parts:
        return np.zeros((0, 2)), np.zeros(0, np.int32)
    return np.concatenate(xy_parts), np.concatenate(id_parts)
