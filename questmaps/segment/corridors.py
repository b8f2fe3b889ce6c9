"""Corridors the network saw in pieces, joined into one room.

A corridor longer than the network's view (a ring round a courtyard, a long office corridor) comes
out of the Mask R-CNN as several straight pieces, most of them faint (scores 0.1-0.7 on the ring
office floors kept out of training, each piece inside one corridor), none covering half of it. Two
room detections are joined here when

- both are elongated: their area is at least ``min_elongation`` times the square of their widest
  inscribed circle's diameter (a corridor piece, not an office);
- they touch over at least ``contact_m``: cell beside cell, with no wall between them (rooms that
  a wall separates never touch, since room masks end at the wall's faces);
- at least one of the two scores under ``room_score``: two confident rooms are two rooms, the
  network said so; a faint piece beside a confident one is the rest of it.

Chains join (a faint piece between two confident ones makes the three one room). A joined room
keeps its best piece's score, so pieces that are all faint stay below the operating threshold.
Measured in ``questmaps evaluate-segmenter``; the figures are in the README.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from questmaps.segment.polygons import mask_to_polygon
from questmaps.segment.types import RoomInstance, Segmentation, TransitionInstance


def _elongation(mask: np.ndarray, cell: float) -> float:
    """Area over the squared diameter of the widest inscribed circle (a square: 1; a 1 x 4 strip: 4)."""
    width = 2.0 * float(ndimage.distance_transform_edt(np.pad(mask, 1)).max()) * cell
    return float(mask.sum()) * cell * cell / max(width, cell) ** 2


def join_corridor_pieces(
    seg: Segmentation, *, room_score: float = 0.5, min_score: float = 0.1, contact_m: float = 1.0,
    min_elongation: float = 3.0,
) -> Segmentation:
    """``seg`` with touching elongated room pieces joined (see the module doc); a new Segmentation
    (``seg`` is unchanged). Rooms under ``min_score`` are left as they are. Transitions that named
    a joined piece as one of their rooms name the joined room instead."""
    cell = seg.grid.cell
    rooms = [r for r in seg.rooms if r.score >= min_score and r.mask.any()]
    if len(rooms) < 2:
        return seg
    boxes, long = [], []
    for r in rooms:
        rows, cols = np.flatnonzero(r.mask.any(1)), np.flatnonzero(r.mask.any(0))
        box = (rows[0], rows[-1] + 1, cols[0], cols[-1] + 1)
        boxes.append(box)
        long.append(_elongation(r.mask[box[0]:box[1], box[2]:box[3]], cell) >= min_elongation)
    parent = list(range(len(rooms)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    need = contact_m / cell
    h, w = seg.grid.shape
    for i in range(len(rooms)):
        if not long[i]:
            continue
        for j in range(i + 1, len(rooms)):
            if not long[j] or min(rooms[i].score, rooms[j].score) >= room_score:
                continue
            a, b = boxes[i], boxes[j]
            if a[0] > b[1] or b[0] > a[1] or a[2] > b[3] or b[2] > a[3]:
                continue  # the boxes do not even touch
            r0, r1 = max(min(a[0], b[0]) - 1, 0), min(max(a[1], b[1]) + 1, h)
            c0, c1 = max(min(a[2], b[2]) - 1, 0), min(max(a[3], b[3]) + 1, w)
            pa, pb = rooms[i].mask[r0:r1, c0:c1], rooms[j].mask[r0:r1, c0:c1]
            if np.count_nonzero(ndimage.binary_dilation(pa) & pb) >= need:
                parent[root(i)] = root(j)
    groups: dict[int, list[int]] = {}
    for i in range(len(rooms)):
        groups.setdefault(root(i), []).append(i)
    groups = {k: g for k, g in groups.items() if len(g) > 1}
    if not groups:
        return seg
    others = np.zeros(seg.grid.shape, bool)
    joined_ids = {rooms[i].room_id for g in groups.values() for i in g}
    for r in seg.rooms:
        if r.room_id not in joined_ids:
            others |= r.mask
    renamed: dict[int, int] = {}
    joined: list[RoomInstance] = []
    for g in groups.values():
        best = max(g, key=lambda i: rooms[i].score)
        mask = np.zeros(seg.grid.shape, bool)
        for i in g:
            mask |= rooms[i].mask
            renamed[rooms[i].room_id] = rooms[best].room_id
        mask |= ndimage.binary_closing(mask) & ~others  # the seams between the pieces
        joined.append(RoomInstance(room_id=rooms[best].room_id, level=seg.level, mask=mask,
                                   polygon=mask_to_polygon(mask, seg.grid), score=rooms[best].score))
    out_rooms = [r for r in seg.rooms if r.room_id not in joined_ids] + joined
    out_rooms.sort(key=lambda r: r.room_id)
    transitions = []
    for t in seg.transitions:
        a, b = renamed.get(t.room_a, t.room_a), renamed.get(t.room_b, t.room_b)
        if a is not None and a == b:
            b = None
        transitions.append(t if (a, b) == (t.room_a, t.room_b) else TransitionInstance(
            transition_id=t.transition_id, level=t.level, mask=t.mask, polygon=t.polygon, score=t.score,
            room_a=a, room_b=b))
    notes = [*seg.notes, f"corridor pieces: {len(joined_ids)} joined into {len(joined)} room(s)"]
    return Segmentation(grid=seg.grid, level=seg.level, rooms=out_rooms, transitions=transitions,
                        method=seg.method, notes=notes)
