"""Objects -> rooms on predicted or ground-truth rooms (paper, Method B.2).

The association itself is ``questmaps.objects.assign.assign_objects`` (point-in-room first, else
the room of the nearest room cell through a KD-tree over all room cells in world XY). Predicted
rooms come as ``Segmentation``s; ground-truth rooms (``RoomGT`` polygons) are drawn on a grid per
level first (``gt_room_segmentations``), so both go through the same code.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import shapely

from questmaps.objects.assign import Assignment, assign_objects
from questmaps.objects.records import ObjectRecords
from questmaps.raster.grid import fit_grid
from questmaps.scene import Level, RoomGT
from questmaps.segment.polygons import polygon_to_mask
from questmaps.segment.types import RoomInstance, Segmentation


def gt_room_segmentations(rooms: Sequence[RoomGT], *, cell_m: float = 0.05, padding_m: float = 0.5) -> list[Segmentation]:
    """One ``Segmentation`` per level holding the ground-truth rooms as masks on a ``cell_m`` grid.

    Room ids are kept; where GT rooms touch, a cell goes to the first room listed (cells disjoint).
    """
    out = []
    for level in sorted({r.level for r in rooms}):
        on_level = [r for r in rooms if r.level == level and not r.polygon.is_empty]
        if not on_level:
            continue
        xy = np.concatenate([shapely.get_coordinates(r.polygon) for r in on_level])
        grid = fit_grid(xy, cell=cell_m, padding_m=padding_m)
        taken = np.zeros(grid.shape, bool)
        instances = []
        for r in on_level:
            mask = polygon_to_mask(r.polygon, grid) & ~taken
            taken |= mask
            instances.append(RoomInstance(r.room_id, r.level, mask, r.polygon, 1.0))
        out.append(Segmentation(grid=grid, level=level, rooms=instances, method="gt"))
    return out


def assign_records(
    records: ObjectRecords, *, segmentations: Sequence[Segmentation], levels: Sequence[Level] = (),
    max_distance_m: float | None = None,
) -> tuple[ObjectRecords, Assignment]:
    """``records`` with ``room_ids`` and ``levels`` set by ``assign_objects`` on their centroids."""
    result = assign_objects(records.centroids, segmentations=segmentations, levels=levels,
                            max_distance_m=max_distance_m)
    out = dataclasses.replace(records, room_ids=result.room_id.astype(np.int64),
                              levels=result.level.astype(np.int64))
    return out, result


def room_id_map(segmentations: Sequence[Segmentation], gt_rooms: Sequence[RoomGT], *,
                min_iou: float = 0.5) -> dict[int, int]:
    """Predicted room id -> the GT room on its level whose polygon overlaps it most (IoU >=
    ``min_iou``), for ``evaluate_object_map(room_map=...)``; unmatched predicted rooms are left out."""
    out: dict[int, int] = {}
    for seg in segmentations:
        gts = [r for r in gt_rooms if r.level == seg.level and not r.polygon.is_empty]
        if not gts:
            continue
        gpolys = np.array([r.polygon for r in gts], dtype=object)
        for room in seg.rooms:
            if room.polygon.is_empty:
                continue
            inter = shapely.area(shapely.intersection(room.polygon, gpolys))
            union = shapely.area(shapely.union(room.polygon, gpolys))
            iou = np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)
            best = int(np.argmax(iou))
            if iou[best] >= min_iou:
                out[room.room_id] = gts[best].room_id
    return out
