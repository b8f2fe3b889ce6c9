"""A training-free room and transition segmenter over the raster channels {D, O_ceiling, O_floor}.

The idea (the geometry the paper's multi-channel input exposes to Mask R-CNN, done by hand):

* Slice occupancy counts only on straight runs (walls, lintels, furniture sides): range outliers,
  which gather around each scanner, rarely line up (``geometric_channels.on_lines``).
* The ceiling slice sees walls and the lintels above doorways, but (almost) no furniture: the
  scanned space (``geometric_channels.observed_mask``) minus the ceiling-slice structure splits
  into rooms at every doorway with a lintel.
* Doorway candidates are cells where the ceiling slice shows structure but the floor slice is
  free, lying between two different rooms and mostly scanned (the floor under a doorway is seen
  from both sides), trimmed to the span between their two jambs.
* Openings without a lintel leave rooms joined. A distance-transform watershed over the free space
  splits them at narrow necks (``geometric_necks``); a split stands only where the neck is a short
  border flanked by two wall ends, and its footprint becomes a transition.
* Rooms are grown back over the wall-face cells (``grow_m``) because GT room polygons run along
  the inner wall faces, and holes from tall furniture are filled.

All parameters are in metres and converted with the grid's cell size, so the segmenter works at any
resolution. Known failure modes (measured in the report of ``questmaps.segment.evaluate``):
open-plan rooms with no neck between them (merged), closed doors (the leaf looks like wall in both
slices: rooms found, transition missed), walls seen only sparsely (far from every scanner, or hidden
by tall furniture: rooms leak into each other), unscanned rooms (found only where their walls are
seen from outside).
"""
from __future__ import annotations

from dataclasses import fields, replace

import cv2
import numpy as np
from scipy import ndimage
from shapely.geometry import Polygon

from questmaps.config import GeometricConfig
from questmaps.errors import InputError
from questmaps.raster.grid import GridSpec, Raster
from questmaps.segment.geometric.channels import (
    CROSS,
    cells,
    close,
    disk,
    observed_mask,
    on_lines,
    window,
)
from questmaps.segment.geometric.necks import neck_opening, split_at_necks
from questmaps.segment.polygons import link_transition, mask_to_polygon
from questmaps.segment.types import RoomInstance, Segmentation, TransitionInstance

_FOUR = ndimage.generate_binary_structure(2, 1)
_EIGHT = ndimage.generate_binary_structure(2, 2)


def _polygon(mask: np.ndarray, grid: GridSpec, simplify_m: float | None) -> Polygon:
    """``mask_to_polygon`` on the mask's bounding box only (the same polygon, much faster)."""
    if not mask.any():
        return Polygon()
    rs, cs = window(mask, 1)
    sub = GridSpec(
        grid.origin_x + cs.start * grid.cell, grid.origin_y + rs.start * grid.cell, grid.cell,
        cs.stop - cs.start, rs.stop - rs.start,
    )
    return mask_to_polygon(mask[rs, cs], sub, simplify_m=simplify_m)


def _link(mask: np.ndarray, room_lab: np.ndarray, reach: int) -> tuple[int | None, int | None]:
    """``link_transition`` on a window around the transition; room k is label k + 1."""
    win = window(mask, reach + 1)
    sub = room_lab[win]
    present = [int(v) for v in np.unique(sub) if v > 0]
    return link_transition(mask[win], [sub == v for v in present], [v - 1 for v in present], reach_cells=reach)


def _between_jambs(door: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """The part of a doorway candidate that lies between its two jambs (wall ends it touches).

    Ceiling-slice clutter next to a doorway (an open leaf's top edge, a lintel seen obliquely)
    widens the candidate into the rooms; the convex hull of the touching wall ends spans only
    the wall's thickness. Candidates without two jambs are returned unchanged.
    """
    win = window(door, 2)
    d = door[win]
    jambs = cv2.dilate(d.astype(np.uint8), CROSS).astype(bool) & walls[win]
    if ndimage.label(jambs, structure=_EIGHT)[1] < 2:
        return door
    rows, cols = np.nonzero(jambs)
    fill = np.zeros(d.shape, np.uint8)
    cv2.fillConvexPoly(fill, cv2.convexHull(np.stack([cols, rows], 1).astype(np.int32)), 1)
    out = np.zeros(door.shape, bool)
    out[win] = d & (fill > 0)
    return out if out.any() else door


def _room_score(mask: np.ndarray, enclosing: np.ndarray) -> float:
    """Solidity (area / convex-hull area) times the share of the outline that is wall or doorway."""
    rows, cols = np.nonzero(mask)
    if len(rows) < 3:
        return 0.0
    hull = cv2.convexHull(np.stack([cols, rows], 1).astype(np.int32))
    # Cell centres: the hull misses half a cell along the outline; count the mask's border half.
    solidity = min(1.0, (mask.sum() - 0.5 * len(hull)) / max(cv2.contourArea(hull), 1.0))
    ring = ndimage.binary_dilation(mask, structure=_EIGHT) & ~mask
    enclosure = float(enclosing[ring].mean()) if ring.any() else 0.0
    return float(np.clip(0.5 * max(solidity, 0.0) + 0.5 * enclosure, 0.0, 1.0))


def doorway_region(strip: np.ndarray, margin_cells: float) -> np.ndarray:
    """A doorway strip (the opening's cells inside the wall) widened across the wall by
    ``margin_cells`` on both sides: the threshold region a transition covers (the benchmark's GT
    transitions reach ``TRANSITION_MARGIN_M`` into both rooms). Follows the strip's minimum-area
    rectangle, so angled walls keep their angle; the strip itself always stays inside."""
    if margin_cells <= 0 or not strip.any():
        return strip
    rows, cols = np.nonzero(strip)
    (cx, cy), (w, h), angle = cv2.minAreaRect(np.stack([cols, rows], 1).astype(np.float32))
    w, h = w + 1.0, h + 1.0  # cell centres -> cell extents
    if w <= h:
        w += 2 * margin_cells
    else:
        h += 2 * margin_cells
    corners = cv2.boxPoints(((cx, cy), (w, h), angle))
    out = np.zeros(strip.shape, np.uint8)
    cv2.fillPoly(out, [np.round(corners).astype(np.int32)], 1)
    return (out > 0) | strip


def join_open_necks(labels: np.ndarray, necks, barrier: np.ndarray, *, reach_cells: int, max_len_cells: float
                    ) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Undo the neck splits that are no wall opening.

    A neck split stands only where the neck is an opening in a wall (two jambs, short border); a
    neck in open space, e.g. furniture narrowing a room, is no room boundary. Returns (roots, the
    neck pairs that stand): ``roots[label]`` is the region each label now belongs to."""
    root = np.arange(labels.max() + 1)

    def find(x: int) -> int:
        while root[x] != x:
            x = root[x]
        return x

    split_pairs = []
    for a, b in necks:
        ok = neck_opening(labels == a, labels == b, barrier, reach_cells=reach_cells, max_len_cells=max_len_cells)
        if ok is None:
            root[find(b)] = find(a)
        else:
            split_pairs.append((a, b))
    return np.array([find(i) for i in range(len(root))]), split_pairs


def geometric_segment(
    raster: Raster,
    settings: GeometricConfig | None = None,
    **overrides: float,
) -> Segmentation:
    """Rooms and transitions of one level's raster without training.

    raster: the level's {D, O_ceiling, O_floor} on its grid (see ``questmaps.raster.grid``).
    settings: ``questmaps.config.GeometricConfig`` (its defaults when None); ``overrides`` replace
        single fields. Its fields:
    wall_gap_m: the thickest wall: the two faces of a wall closer than this are joined into one band.
    line_m, line_fill: slice occupancy counts only on straight runs at least ``line_m`` long and
        ``line_fill`` occupied (walls, lintels, furniture sides); scattered stray points are dropped.
    observed_window_m: points are counted in windows this wide to decide which cells were scanned
        (see ``geometric_channels.observed_mask``).
    neck_ratio, max_opening_m: a free-space neck splits two regions when its width is under
        ``neck_ratio`` times the smaller region's widest inscribed circle and at most ``max_opening_m``.
    min_room_area_m2: smaller regions are merged into a neighbour or dropped.
    door_width_m: (min, max) length along the wall of a transition with a lintel.
    door_seen: least share of a doorway's cells that hold points (the floor under it is seen).
    grow_m: rooms grow back over the wall-face cells by this much, and by at least one cell (a face's
        points fall either side of the cell border it runs along; GT rooms end at the face).
    door_margin_m: a transition is its opening widened by this much into both rooms (the threshold
        a robot crosses; the synthetic benchmark's GT uses 0.15 m). 0 keeps the bare wall strip.
    simplify_m: polygon simplification tolerance (default half a cell).

    Returns a ``Segmentation`` (method ``"geometric"``) with disjoint room masks on ``raster.grid``,
    transitions linked to the two rooms they join and heuristic scores in [0, 1] (rooms: solidity and
    how much of the outline is wall; transitions: 0.9 with a lintel, 0.6 for a neck split).
    Raises ``InputError`` when the raster holds no observed cell or no region large enough for a room.
    """
    s = _settings(settings, overrides)
    wall_gap_m, line_m, line_fill = s.wall_gap_m, s.line_m, s.line_fill
    observed_window_m, neck_ratio, max_opening_m = s.observed_window_m, s.neck_ratio, s.max_opening_m
    min_room_area_m2, door_width_m, door_seen = s.min_room_area_m2, s.door_width_m, s.door_seen
    grow_m, door_margin_m, simplify_m = s.grow_m, s.door_margin_m, s.simplify_m
    grid = raster.grid
    cell = grid.cell
    for name in ("density", "o_ceiling", "o_floor"):
        if getattr(raster, name).shape != grid.shape:
            raise InputError(f"raster channel {name} has shape {getattr(raster, name).shape}, grid {grid.shape}")
    seen = raster.density > 0
    if not seen.any():
        raise InputError(f"level {raster.level}: the raster has no observed floor (density is zero everywhere)")

    line = cells(line_m, cell, minimum=3)
    occ_c = on_lines(raster.o_ceiling, length_cells=line, fill=line_fill)
    occ_f = on_lines(raster.o_floor, length_cells=line, fill=line_fill)
    observed = observed_mask(raster.density, window_cells=cells(observed_window_m, cell, minimum=3) | 1)
    radius = cells(wall_gap_m / 2.0, cell)
    barrier = close(occ_c, radius)  # walls and lintels, wall interiors filled
    # Floor-slice structure (walls, furniture, door leaves): doorway gaps stay open. Not the AND
    # of both slices: a wall's points in the two slices often land a cell apart.
    walls = close(occ_f, radius)
    domain = observed & ~barrier
    domain = ndimage.binary_opening(domain, structure=_FOUR)  # one-cell slivers along walls

    labels, necks = split_at_necks(
        domain,
        cell=cell,
        neck_ratio=neck_ratio,
        max_opening_m=max_opening_m,
        min_room_area_m2=min_room_area_m2,
    )
    reach = cells(wall_gap_m / 2.0, cell) + 1
    max_len = max_opening_m / cell + 2
    roots, split_pairs = join_open_necks(labels, necks, barrier, reach_cells=reach, max_len_cells=max_len)
    labels = roots[labels]
    min_cells = min_room_area_m2 / (cell * cell)
    areas = np.bincount(labels.ravel(), minlength=len(roots))
    ids = [i for i in range(1, len(roots)) if roots[i] == i and areas[i] >= min_cells]
    openings = sorted(
        {tuple(sorted((ids.index(roots[a]) + 1, ids.index(roots[b]) + 1)))
         for a, b in split_pairs if roots[a] != roots[b] and roots[a] in ids and roots[b] in ids}
    )
    if not ids:
        raise InputError(
            f"level {raster.level}: no free floor region of at least {min_room_area_m2} m² "
            "(is the floor observed and the ceiling slice not all occupied?)"
        )

    # Doorways with a lintel: ceiling-slice structure where the floor slice is free.
    candidates = barrier & ~walls

    # Rooms (label k + 1 for room k): fill holes (tall furniture, pillars), then grow over the
    # wall-face cells, doorway faces included: GT rooms end at the face, doorways span between.
    room_lab = np.zeros(grid.shape, np.int32)
    boxes = ndimage.find_objects(labels)
    for k, i in enumerate(ids):
        win = boxes[i - 1]
        filled = ndimage.binary_fill_holes(labels[win] == i) & (room_lab[win] == 0)
        room_lab[win][filled] = k + 1
    for _ in range(cells(grow_m, cell, minimum=1)):
        grown = cv2.dilate(room_lab.astype(np.uint16), CROSS).astype(np.int32)
        add = (room_lab == 0) & barrier & (grown > 0)
        room_lab[add] = grown[add]
    # Opening cuts the one-cell slivers that run along wall faces off the doorway strips; a strip
    # that is itself that thin (coarse cells) is kept whole.
    # A doorway lies between two different rooms: ceiling-only wall stretches (a wall hidden
    # behind furniture in the floor slice, a window) that a single room lines are no doorways.
    reach_disk = disk(reach)
    near_max = cv2.dilate(room_lab.astype(np.uint16), reach_disk)
    near_min = cv2.erode(np.where(room_lab > 0, room_lab, 65535).astype(np.uint16), reach_disk)
    between = (near_min < 65535) & (near_max != near_min)
    cand = candidates & (room_lab == 0) & between
    opened = cv2.morphologyEx(cand.astype(np.uint8), cv2.MORPH_OPEN, CROSS) > 0
    cand_lab, n_cand = ndimage.label(cand, structure=_EIGHT)
    survives = np.zeros(n_cand + 1, bool)
    survives[cand_lab[opened]] = True
    doorway = opened | (cand & ~survives[cand_lab])
    # The jamb faces straddle the opening's ends as wall faces straddle a room's edge: one more cell.
    doorway |= (cv2.dilate(doorway.astype(np.uint8), CROSS) > 0) & barrier & (room_lab == 0)
    doors, _ = ndimage.label(doorway, structure=_EIGHT)

    trans: list[tuple[np.ndarray, float]] = []
    lo_w, hi_w = (w / cell for w in door_width_m)
    for d, win in enumerate(ndimage.find_objects(doors), start=1):
        rows, cols = np.nonzero(doors[win] == d)
        (_, _), (w, h), _ = cv2.minAreaRect(np.stack([cols, rows], 1).astype(np.float32))
        length, thickness = max(w, h) + 1, min(w, h) + 1
        if not (lo_w <= length <= hi_w) or thickness * cell > wall_gap_m + 2 * cell:
            continue
        # The floor under a doorway is seen from both rooms; a wall whose floor-slice face is
        # hidden behind furniture has an unseen interior instead.
        if (raster.density[win][doors[win] == d] > 0).mean() < door_seen:
            continue
        m = _between_jambs(doors == d, walls)
        a, b = _link(m, room_lab, reach)
        if a is not None and b is not None:
            trans.append((m, 0.9))
    core = barrier & (room_lab == 0)  # walls without the face cells the rooms grew over
    for ka, kb in openings:
        strip = neck_opening(
            room_lab == ka, room_lab == kb, core, reach_cells=reach, max_len_cells=max_opening_m / cell + 2
        )
        if strip is not None:
            trans.append((strip, 0.6))
            # The opening's footprint is doorway, not room: GT rooms end at the wall line.
            room_lab[strip] = 0

    enclosing = barrier | candidates
    rooms = []
    for k in range(len(ids)):
        m = room_lab == k + 1
        rooms.append(
            RoomInstance(
                room_id=k,
                level=raster.level,
                mask=m,
                polygon=_polygon(m, grid, simplify_m),
                score=_room_score(m, enclosing),
            )
        )
    transitions = []
    for t, (strip, s) in enumerate(trans):
        a, b = _link(strip, room_lab, reach)
        m = doorway_region(strip, door_margin_m / cell)
        transitions.append(
            TransitionInstance(
                transition_id=t,
                level=raster.level,
                mask=m,
                polygon=_polygon(m, grid, simplify_m),
                score=s,
                room_a=a,
                room_b=b,
            )
        )
    notes = [f"{len(openings)} room pair(s) split at an opening without a lintel"] if openings else []
    return Segmentation(
        grid=grid, level=raster.level, rooms=rooms, transitions=transitions, method="geometric", notes=notes
    )


def _settings(settings: GeometricConfig | None, overrides: dict) -> GeometricConfig:
    """The settings checked: every length > 0, door widths a [min, max] pair."""
    s = settings or GeometricConfig()
    if overrides:
        unknown = sorted(set(overrides) - {f.name for f in fields(GeometricConfig)})
        if unknown:
            raise InputError(f"unknown geometric segmenter parameter(s) {unknown}")
        s = replace(s, **overrides)
    widths = tuple(float(w) for w in s.door_width_m)
    lo, hi = widths if len(widths) == 2 else (0.0, -1.0)
    if not 0 < lo <= hi:
        raise InputError(f"geometric segmenter: door_width_m must be [min, max] with 0 < min <= max, got {widths}")
    for name in ("wall_gap_m", "line_m", "line_fill", "observed_window_m", "neck_ratio", "max_opening_m"):
        if not getattr(s, name) > 0:
            raise InputError(f"geometric segmenter: {name} must be > 0, got {getattr(s, name)}")
    if s.min_room_area_m2 < 0 or s.grow_m < 0 or s.door_margin_m < 0:
        raise InputError("geometric segmenter: min_room_area_m2, grow_m and door_margin_m must be >= 0")
    return replace(s, door_width_m=widths)


class GeometricSegmenter:
    """``geometric_segment`` with its settings bound (``questmaps.config.GeometricConfig``; its
    defaults when None; ``overrides`` replace single fields)."""

    name = "geometric"

    def __init__(self, settings: GeometricConfig | None = None, **overrides: float) -> None:
        self.settings = _settings(settings, overrides)

    def describe(self) -> str:
        return "geometric (no model)"

    def segment(self, raster: Raster) -> Segmentation:
        """Rooms and transitions of ``raster`` (one level)."""
        return geometric_segment(raster, self.settings)
