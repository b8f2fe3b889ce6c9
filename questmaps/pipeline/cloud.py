"""The bundle's copy of the scan: voxel-downsampled points, each with the room it falls in."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from questmaps.objects.assign import NO_ROOM
from questmaps.scene import Level, Scene
from questmaps.segment.types import Segmentation


def downsample_cloud(
    scene: Scene, segs: Sequence[Segmentation], levels: Sequence[Level], *, voxel_m: float
):
    """Voxel-downsampled points float32 (M, 3) m, colours uint8 (M, 3) or None, each point's room
    int32 (M,) (the room mask of its level's cell; -1 outside rooms)."""
    pts = scene.points
    if len(pts) == 0:
        return pts, None, np.zeros(0, np.int32)
    # One point per occupied voxel (the first in scan order): exact integer voxel keys grouped by
    # one sort (``group_keys``), a fraction of the CPU time of open3d's voxel_down_sample.
    # Column by column (the same keys as whole-array arithmetic): a reduction over axis 0 of a
    # narrow (N, 3) array walks it row by row, and (N, 3) int64 temporaries triple the memory.
    key = np.zeros(len(pts), np.int64)
    mult = 1
    for d in range(3):
        col = pts[:, d]
        v = np.floor((col - col.min()) / voxel_m).astype(np.int64)
        span = int(v.max()) + 1
        v *= mult
        key += v
        mult *= span
    from questmaps.levels import first_indices, split_levels

    keep = first_indices(key)  # the first point of each voxel, in voxel-key order
    del key
    out = pts[keep]
    cols = scene.colors[keep] if scene.colors is not None else None
    rooms = np.full(len(out), NO_ROOM, np.int32)
    by_level = {s.level: s for s in segs}
    if not by_level or not levels:
        return out, cols, rooms
    for lv, idx in zip(levels, split_levels(out, list(levels))):  # the storeys' own cut
        seg = by_level.get(lv.index)
        if seg is None:
            continue
        owner = np.full(seg.grid.shape, NO_ROOM, np.int32)
        for r in seg.rooms:
            owner[r.mask] = r.room_id
        cr = np.floor(seg.grid.world_to_pixel(out[idx, :2])).astype(np.int64)
        ok = (
            (cr[:, 0] >= 0)
            & (cr[:, 0] < seg.grid.width)
            & (cr[:, 1] >= 0)
            & (cr[:, 1] < seg.grid.height)
        )
        rooms[idx[ok]] = owner[cr[ok, 1], cr[ok, 0]]
    return out, cols, rooms
