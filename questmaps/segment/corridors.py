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

Corridors the network did not see at all, or only in part, are filled in from the geometry
(:func:`fill_corridors`): the scanned floor that no kept room claims and no wall crosses is a
corridor where it is large (``min_m2``), elongated (``min_elongation``) and borders at least
``min_neighbours`` kept rooms (a corridor serves the rooms along it). Such a region that touches
an elongated kept room over ``contact_m`` with no wall between is the rest of that corridor and
joins it; any other becomes a room of its own, scored ``score``. Floor the scanner did not reach
inside the corridor (patches under ``hole_m2`` that scanned floor surrounds) counts as floor: a
survey leaves such shadows behind doors and around corners.
Measured in ``questmaps evaluate-segmenter``; the figures are in the README.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from questmaps.segment.polygons import largest_component, mask_to_polygon
from questmaps.segment.types import RoomInstance, Segmentation, TransitionInstance


def elongation(mask: np.ndarray, cell: float) -> float:
    """Area over the squared diameter of the widest inscribed circle (a square: 1; a 1 x 4 strip: 4)."""
    width, length = width_length(mask, cell)
    return length / width


def width_length(mask: np.ndarray, cell: float) -> tuple[float, float]:
    """The diameter of the widest inscribed circle and the area over it, in metres: a corridor's
    width and the length of its centre line (a 2 x 30 m strip: 2 and 30; a ring: its loop)."""
    width = max(2.0 * float(ndimage.distance_transform_edt(np.pad(mask, 1)).max()) * cell, cell)
    return width, float(mask.sum()) * cell * cell / width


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
        long.append(elongation(r.mask[box[0]:box[1], box[2]:box[3]], cell) >= min_elongation)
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


def _grow(mask: np.ndarray, radius: float) -> np.ndarray:
    """``mask`` dilated by a disk of ``radius`` cells (a distance transform: as fast for any radius)."""
    return ndimage.distance_transform_edt(~mask) <= radius


def _shrink(mask: np.ndarray, radius: float) -> np.ndarray:
    """``mask`` eroded by a disk of ``radius`` cells (outside the array counts as outside the mask)."""
    return ndimage.distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1] > radius


def _fill_small_holes(mask: np.ndarray, max_cells: int) -> np.ndarray:
    """``mask`` with its holes of at most ``max_cells`` cells filled (a courtyard stays a hole)."""
    holes = ndimage.binary_fill_holes(mask) & ~mask
    lab, n = ndimage.label(holes)
    if n == 0:
        return mask
    small = np.bincount(lab.ravel()) <= max_cells
    small[0] = False
    return mask | small[lab]


def _box(mask: np.ndarray, pad: int, shape: tuple[int, int]) -> tuple[slice, slice]:
    rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
    return (slice(max(rows[0] - pad, 0), min(rows[-1] + 1 + pad, shape[0])),
            slice(max(cols[0] - pad, 0), min(cols[-1] + 1 + pad, shape[1])))


def _seen_floor(raster, *, window_m: float, share: float, hole_m2: float) -> np.ndarray:
    """Cells the scanner saw: at least ``share`` of the cells within ``window_m`` hold points, plus
    the unseen patches under ``hole_m2`` that seen cells surround."""
    cell = raster.grid.cell
    size = max(int(round(window_m / cell)) | 1, 1)
    seen = ndimage.uniform_filter((raster.density > 0).astype(np.float32), size=size) > share
    holes, n = ndimage.label(~seen)
    if n:
        area = np.bincount(holes.ravel()) * cell * cell
        small = area < hole_m2
        small[0] = False
        seen |= small[holes]
    return seen


def _walls(raster, *, min_cells: int) -> np.ndarray:
    """Occupied cells of either slice, without specks of fewer than ``min_cells`` cells (scan
    noise, a lamp cord), widened by one cell."""
    wall = raster.o_ceiling | raster.o_floor
    lab, n = ndimage.label(wall, np.ones((3, 3), bool))
    if n:
        size = np.bincount(lab.ravel())
        keep = size >= min_cells
        keep[0] = False
        wall = keep[lab]
    return ndimage.binary_dilation(wall)


def fill_corridors(
    seg: Segmentation, raster, *, room_score: float = 0.5, score: float = 0.6, min_m2: float = 8.0,
    min_elongation: float = 3.0, min_neighbours: int = 2, contact_m: float = 1.0, open_m: float = 0.3,
    hole_m2: float = 15.0, band_m: float = 0.4, bridge_m: float = 0.5, seen_window_m: float = 0.45,
    seen_share: float = 0.15, min_wall_cells: int = 12,
) -> Segmentation:
    """``seg`` with the corridors no kept room claims filled in (see the module doc); a new
    Segmentation. Rooms scoring under ``room_score`` neither claim floor nor take in a corridor.
    A filled corridor that joins a kept room keeps that room's id and score; a new one gets the
    next free id. Transitions are left as they are (their rooms are linked later)."""
    cell = seg.grid.cell
    kept = [r for r in seg.rooms if r.score >= room_score and r.mask.any()]
    if not kept:
        return seg
    shape = seg.grid.shape
    seen = _seen_floor(raster, window_m=seen_window_m, share=seen_share, hole_m2=hole_m2)
    walls = _walls(raster, min_cells=min_wall_cells)
    owner = np.full(shape, -1, np.int32)  # index into ``kept`` of the room holding each cell
    for i, r in enumerate(kept):
        owner[r.mask] = i
    claimed = owner >= 0
    free = seen & ~walls & ~ndimage.binary_dilation(claimed, iterations=2)
    # the regions are found on cells of about 0.1 m (a corridor is a metre or more wide), then
    # taken back to the raster's cells
    f = max(int(round(0.1 / cell)), 1)
    h, w = shape
    pad = ((0, -h % f), (0, -w % f))
    coarse = np.pad(free, pad).reshape((h + pad[0][1]) // f, f, (w + pad[1][1]) // f, f).mean((1, 3)) >= 0.5
    radius = max(open_m / (cell * f), 1.0)
    core = _grow(_shrink(coarse, radius), radius)
    bridge = max(bridge_m / (cell * f), 1.0)
    # pieces closer than ``bridge_m`` are one region (a door leaf, a post between them)
    lab, n = ndimage.label(_shrink(_grow(core, bridge), bridge) & coarse)
    if n == 0:
        return seg
    index = np.arange(1, n + 1)
    area = ndimage.sum(core, lab, index) * (cell * f) ** 2
    # a first look at how elongated each region is, on the coarse cells: only likely corridors
    # are looked at closely
    inside = lab > 0
    deepest = np.zeros(n + 1)
    np.maximum.at(deepest, lab[inside], ndimage.distance_transform_edt(inside)[inside])
    width = 2.0 * deepest[1:] * cell * f
    likely = (area >= min_m2) & (area >= 0.5 * min_elongation * np.maximum(width, cell * f) ** 2)
    if not likely.any():
        return seg
    lab = np.repeat(np.repeat(lab, f, 0), f, 1)[:h, :w] * free
    band = max(int(round(band_m / cell)), 1)
    need = contact_m / cell
    lintel = ndimage.binary_dilation(raster.o_ceiling)
    long_room: dict[int, bool] = {}
    by_id = {r.room_id: r for r in kept}
    parent: dict[int, int] = {}

    def root(i: int) -> int:
        while parent.get(i, i) != i:
            i = parent[i]
        return i

    extra: dict[int, list[np.ndarray]] = {}
    added: list[np.ndarray] = []
    objs = ndimage.find_objects(lab)
    for k in np.flatnonzero(likely):
        sl = tuple(slice(max(s.start - band - 4, 0), min(s.stop + band + 4, dim))
                   for s, dim in zip(objs[k], shape))
        m = _shrink(_grow(lab[sl] == k + 1, 3), 3) & ~raster.o_ceiling[sl] & ~claimed[sl]
        m = _fill_small_holes(m, int(1.0 / (cell * cell))) & ~claimed[sl]
        if not m.any() or elongation(m, cell) < min_elongation:
            continue
        rim = _grow(m, band) & ~m
        near = owner[sl]
        touching = np.unique(near[rim & (near >= 0)])
        if len(touching) < min_neighbours:
            continue
        contact = np.bincount(near[_grow(m, 4) & ~lintel[sl] & (near >= 0)], minlength=len(kept))
        joins = []
        for i in touching:
            r = kept[int(i)]
            if contact[i] < need:
                continue
            if r.room_id not in long_room:
                long_room[r.room_id] = elongation(r.mask[_box(r.mask, 0, shape)], cell) >= min_elongation
            if long_room[r.room_id]:
                joins.append(r.room_id)
        full = np.zeros(shape, bool)
        full[sl] = m
        if not joins:
            added.append(full)
            continue
        for other in joins[1:]:
            ra, rb = root(joins[0]), root(other)
            if ra != rb:
                parent[rb] = ra
        extra.setdefault(joins[0], []).append(full)
    if not extra and not added:
        return seg
    groups: dict[int, list[int]] = {}
    for rid in {*extra, *parent}:
        groups.setdefault(root(rid), []).append(rid)
    others = np.zeros(shape, bool)
    members = {rid for g in groups.values() for rid in g} | set(groups)
    for r in kept:
        if r.room_id not in members:
            others |= r.mask
    renamed: dict[int, int] = {}
    grown: dict[int, RoomInstance] = {}
    for top, ids in groups.items():
        ids = sorted({top, *ids})
        best = max(ids, key=lambda i: by_id[i].score)
        mask = np.zeros(shape, bool)
        for i in ids:
            mask |= by_id[i].mask
            for piece in extra.get(i, []):
                mask |= piece
            renamed[i] = best
        box = _box(mask, 4, shape)
        mask[box] |= _shrink(_grow(mask[box], 3), 3) & ~others[box]  # the seams
        grown[best] = RoomInstance(room_id=best, level=seg.level, mask=mask,
                                   polygon=mask_to_polygon(mask, seg.grid), score=by_id[best].score)
    rooms = [grown.get(r.room_id, r) for r in seg.rooms if renamed.get(r.room_id, r.room_id) == r.room_id]
    next_id = max((r.room_id for r in seg.rooms), default=-1) + 1
    for j, mask in enumerate(added):
        rooms.append(RoomInstance(room_id=next_id + j, level=seg.level, mask=mask,
                                  polygon=mask_to_polygon(mask, seg.grid), score=score))
    # the rooms under ``room_score`` keep only what no kept room now holds (cells: at most one room)
    held = np.zeros(shape, bool)
    for r in rooms:
        if r.score >= room_score:
            held |= r.mask
    out = []
    for r in rooms:
        if r.score < room_score and (r.mask & held).any():
            mask = largest_component(r.mask & ~held)
            if mask.sum() * cell * cell < 1.0:
                continue
            r = RoomInstance(room_id=r.room_id, level=r.level, mask=mask,
                             polygon=mask_to_polygon(mask, seg.grid), score=r.score)
        out.append(r)
    transitions = []
    for t in seg.transitions:
        a, b = renamed.get(t.room_a, t.room_a), renamed.get(t.room_b, t.room_b)
        transitions.append(t if (a, b) == (t.room_a, t.room_b) else TransitionInstance(
            transition_id=t.transition_id, level=t.level, mask=t.mask, polygon=t.polygon, score=t.score,
            room_a=a, room_b=None if a == b else b))
    notes = [*seg.notes, f"corridors filled in: {len(grown)} extended, {len(added)} added"]
    return Segmentation(grid=seg.grid, level=seg.level, rooms=out, transitions=transitions,
                        method=seg.method, notes=notes)
