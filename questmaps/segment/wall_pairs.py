"""The pairs of rooms that meet, and the doorways found in the wall between them.

Shared by the wall gaps (:mod:`questmaps.segment.doorways`) and the closed doors read from the scan
(:mod:`questmaps.segment.closed_doors`): both walk the pairs of predicted rooms whose masks come
within a band of each other and read the strip of cells between them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class Gap:
    """A doorway found in the geometry: ``mask`` bool (H, W) on the raster grid, the two rooms
    (``room_id``, a < b) it joins, its width along the wall (m)."""

    mask: np.ndarray
    room_a: int
    room_b: int
    width_m: float


def _crop(box: tuple[int, int, int, int], shape: tuple[int, int], pad: int) -> tuple[slice, slice]:
    r0, r1, c0, c1 = box
    return (slice(max(r0 - pad, 0), min(r1 + pad, shape[0])), slice(max(c0 - pad, 0), min(c1 + pad, shape[1])))


def room_pairs(room_masks: list[np.ndarray], shape: tuple[int, int], band: int, *, min_contact: float):
    """The pairs of rooms that meet: (i, j, crop, da, db, zone, line) for each pair of masks
    whose boxes come within ``band`` cells, read in a crop round both: ``da`` / ``db`` the
    distance (cells) from each room, ``zone`` the cells within ``band`` of both, ``line`` those about
    as far from one as from the other (at least ``min_contact`` of them, else the pair is skipped)."""
    boxes = []
    for m in room_masks:
        rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
        boxes.append((rows[0], rows[-1] + 1, cols[0], cols[-1] + 1) if len(rows) else None)
    for i in range(len(room_masks)):
        for j in range(i + 1, len(room_masks)):
            bi, bj = boxes[i], boxes[j]
            if bi is None or bj is None:
                continue
            box = (max(bi[0], bj[0]) - band, min(bi[1], bj[1]) + band,
                   max(bi[2], bj[2]) - band, min(bi[3], bj[3]) + band)
            if box[0] >= box[1] or box[2] >= box[3]:
                continue
            sl = _crop(box, shape, band)
            a, b = room_masks[i][sl], room_masks[j][sl]
            if not a.any() or not b.any():
                continue
            da = ndimage.distance_transform_edt(~a)
            db = ndimage.distance_transform_edt(~b)
            zone = (da <= band) & (db <= band)
            line = zone & (np.abs(da - db) <= 1.0)
            if line.sum() < min_contact:
                continue
            yield i, j, sl, da, db, zone, line
