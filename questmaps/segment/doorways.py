"""Doorways from geometry: gaps of door width in the wall between two predicted rooms.

Where two predicted rooms face each other across a wall, the floor slice ``O_floor`` shows the
wall as occupied cells and a doorway as a gap in it. For every pair of rooms within
``2 * band_m`` of each other, the cells about as far from one room as from the other
(``|d_a - d_b| <= 1`` cell, both within ``band_m``) trace the line between them; the runs of that
line that have no floor-slice wall within ``wall_pad_m`` are gaps. A gap is a doorway when

- it is ``min_width_m``-``max_width_m`` long along the line (door widths 0.6-2.5 m),
- wall is seen on that line beyond both of its ends (a gap in a wall, not the end of one),
- at least ``min_floor_share`` of it holds scan points (``D`` > 0): the scanner saw floor
  through it; an unscanned stretch of wall or a pane of glass shows (almost) nothing there;
- at most ``max_lintel_share`` of it has a lintel in the ceiling slice ``O_ceiling``: a doorway
  with a lintel is what the network finds well (the ceiling slice shows it), and a floor-slice
  gap under a wall that goes on above it is mostly furniture hiding the wall at floor height. The
  gaps kept are the openings from floor to ceiling, the network's blind spot (openings without a
  lintel were found 64 % of the time on the test houses).

Every room of a building has a way in. A room that no doorway (scoring at least ``room_score``) joins
to another room after that, a *lone* room, gets the network's best doorway candidate below the
operating threshold that joins it to a neighbouring room (``lone_rooms``; at least
``lone_min_score``, promoted to ``lone_score``). Closed doors are where this matters: the leaf
reads as wall in both slices, and the network finds them less surely than open ones.

Closed doors are read from the scan as well (``closed_doors``; :mod:`questmaps.segment.closed_doors`):
a door-wide stretch of the wall between two rooms whose face steps back, in the raster's door band
of points, is handled as a gap is (confirmed, or added where no doorway joins the two rooms).

A predicted transition overlapping such a gap is *confirmed*: it is linked to exactly the two
rooms the gap joins and scores at least ``confirm_score`` (so a doorway the network saw faintly is
kept). A gap no predicted transition overlaps is *added*, scored ``add_score``: its mask is the gap
widened by ``margin_m`` into the two rooms (walls left out), the threshold zone of a ground-truth
doorway. Only rooms scoring at least ``room_score`` count (an evaluation keeps low-score rooms for
AP). No network, no training: ``questmaps evaluate-segmenter`` measures what it adds, in mask
P/R/F1 and in the room graph's edges (``room_graph``: the links a route needs).

Measured with the shipped checkpoint (default map settings otherwise) on generated houses never
trained on, 12 (seeds 3000-3011, where the lintel rule was chosen) and 24 (seeds 2000-2023), and
on 4 ring office floors (a plan kept out of training), doorway F1 / room-graph edge F1:
without gap doorways 0.834 / 0.821, 0.849 / 0.869 and 0.618 / 0.564; with gaps but no lintel
rule 0.836 / 0.835, 0.812 / 0.840 and 0.561 / 0.321; with the rule (the default) 0.856 / 0.847,
0.846 / 0.872 and 0.608 / 0.500. On the ring floors, glass partitions look like openings from
floor to ceiling; that loss is the price of the route through the open doorways of houses.

The doorways of lone rooms were chosen on the 12 houses (doorway F1 0.856 -> 0.881) and checked on
the 24 (0.846 -> 0.856, room-graph F1 0.872 -> 0.887), on the benchmark's test houses (doorway
recall 0.825 -> 0.853, precision 0.947 -> 0.915, room-graph F1 0.874 -> 0.898) and on the ring
floors (recall 0.487 -> 0.568, precision 0.809 -> 0.680), ``questmaps evaluate-segmenter`` with
and without ``segmenter.doorways.lone_rooms``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from questmaps.raster.grid import Raster
from questmaps.segment.closed_doors import find_closed_doors
from questmaps.segment.polygons import link_transition, mask_to_polygon
from questmaps.segment.types import Segmentation, TransitionInstance
from questmaps.segment.wall_pairs import Gap, room_pairs


def find_gaps(
    raster: Raster, room_masks: list[np.ndarray], room_ids: list[int], *, band_m: float = 0.4,
    min_width_m: float = 0.5, max_width_m: float = 2.5, min_floor_share: float = 0.5,
    margin_m: float = 0.15, flank_m: float = 0.3, chance: float = 0.01, window_m: float = 1.5,
    max_lintel_share: float = 1.0,
) -> list[Gap]:
    """Door-width gaps in the floor-slice walls between pairs of rooms (see the module doc).

    raster: a level's raster (its ``D`` and ``O_floor`` channels are read); room_masks: bool
    (H, W) each, disjoint, on the raster grid; room_ids: one per mask.

    Per pair, the strip of cells within ``band_m`` of both rooms is read as a 1-D profile along
    its main axis (one bin per cell): a bin is wall when any floor-slice cell of the strip falls
    in it, so a sparse scan of a wall (hits on either face, a few per metre) still reads as wall,
    while a doorway is a run of empty bins. ``flank_m``: wall must show within this distance
    beyond both ends of the run. ``chance``: a run is kept only when a wall scanned as sparsely
    as this one (its share of bins with a hit) would show such a run of misses with at most
    this probability (``window_m``: how far beside the run the wall's hit rate is read).
    ``min_width_m`` is a little under the narrowest door: jambs and leaves narrow the gap seen.
    ``max_lintel_share``: the largest share of the run with ceiling-slice hits (1 keeps every gap).
    """
    grid = raster.grid
    cell = grid.cell
    shape = grid.shape
    if len(room_masks) < 2:
        return []
    observed = np.asarray(raster.density) > 0
    wall = np.asarray(raster.o_floor, bool)
    lintel = np.asarray(raster.o_ceiling, bool)
    band = max(2, int(round(band_m / cell)))
    margin = margin_m / cell
    flank = max(1, int(round(flank_m / cell)))
    window = max(flank, int(round(window_m / cell)))
    lo_bins, hi_bins = min_width_m / cell, max_width_m / cell
    gaps: list[Gap] = []
    for i, j, sl, da, db, zone, line in room_pairs(room_masks, shape, band, min_contact=lo_bins):
        for mask_crop, width in _runs(zone, line, wall[sl], observed[sl], da, db, lo_bins=lo_bins,
                                      hi_bins=hi_bins, flank=flank, min_floor_share=min_floor_share,
                                      margin=margin, chance=chance, window=window,
                                      lintel=lintel[sl], max_lintel_share=max_lintel_share):
            mask = np.zeros(shape, bool)
            mask[sl] = mask_crop
            gaps.append(Gap(mask=mask, room_a=int(min(room_ids[i], room_ids[j])),
                            room_b=int(max(room_ids[i], room_ids[j])), width_m=float(width * cell)))
    return gaps


def _runs(zone, line, wall, observed, da, db, *, lo_bins, hi_bins, flank, min_floor_share, margin,
          chance, window, lintel=None, max_lintel_share=1.0):
    """(mask, width in cells) of each doorway run of one pair's strip (crop arrays)."""
    rr, cc = np.nonzero(line)
    pts = np.c_[rr, cc].astype(np.float64)
    centre = pts.mean(0)
    _, _, vt = np.linalg.svd(pts - centre, full_matrices=False)
    axis = vt[0]
    zr, zc = np.nonzero(zone)
    s = np.floor((zr - centre[0]) * axis[0] + (zc - centre[1]) * axis[1]).astype(np.int64)
    s_line = np.floor((pts - centre) @ axis).astype(np.int64)
    lo = min(s.min(), s_line.min())
    n = int(max(s.max(), s_line.max()) - lo + 1)
    has_line = np.bincount(s_line - lo, minlength=n) > 0
    # Wall hits count between the two rooms only (an open door leaf stands inside a room).
    sep = float(np.median(da[rr, cc] + db[rr, cc]))
    between = np.maximum(da[zr, zc], db[zr, zc]) <= sep + 1.5
    hit = np.bincount(s - lo, weights=wall[zr, zc] & between, minlength=n) > 0
    # the ceiling slice over the same line: a lintel (or the wall going on above a gap that is
    # only furniture hiding the wall at floor height)
    head = (np.bincount(s - lo, weights=lintel[zr, zc] & between, minlength=n) > 0) if lintel is not None \
        else np.zeros(n, bool)
    # floor seen through the gap: cells of neither room (the wall's footprint), else the line
    inside = (np.minimum(da[zr, zc], db[zr, zc]) >= 1) & between
    seen = np.bincount(s - lo, weights=observed[zr, zc] & inside, minlength=n) > 0
    seen |= np.bincount(s - lo, weights=inside, minlength=n) == 0
    # a slanted line skips a bin now and then: close those one-bin holes
    has_line = ndimage.binary_closing(np.r_[True, has_line, True], structure=np.ones(3, bool))[1:-1]
    free = has_line & ~hit
    out = []
    k = 0
    while k < n:
        if not free[k]:
            k += 1
            continue
        e = k
        while e + 1 < n and free[e + 1]:
            e += 1
        width = e - k + 1
        ok = lo_bins <= width <= hi_bins
        ok = ok and hit[max(k - flank, 0):k].any() and hit[e + 1:e + 1 + flank].any()
        ok = ok and seen[k:e + 1].mean() >= min_floor_share
        ok = ok and head[k:e + 1].mean() <= max_lintel_share
        # How often the scan shows this wall beside the run (window bins each side): a run of
        # misses this long by chance in so sparse a wall is no door.
        side = np.r_[max(k - window, 0):k, e + 1:min(e + 1 + window, n)]
        p_hit = float(hit[side].sum()) / max(float(has_line[side].sum()), 1.0)
        ok = ok and (1.0 - min(p_hit, 1.0)) ** width <= chance
        if ok:
            on = (s_line - lo >= k) & (s_line - lo <= e)
            reach = float(np.median((da[rr, cc] + db[rr, cc])[on])) + margin
            sel = (s - lo >= k) & (s - lo <= e)
            mask = np.zeros(zone.shape, bool)
            mask[zr[sel], zc[sel]] = True
            mask &= (da <= reach) & (db <= reach) & ~wall
            if mask.any():
                out.append((mask, width))
        k = e + 1
    return out


def add_geometric_doorways(
    seg: Segmentation, raster: Raster, *, room_score: float = 0.5, add_score: float = 0.6,
    confirm_score: float = 0.7, add: bool = True, confirm: bool = True, confirm_iou: float = 0.3,
    one_per_pair: bool = True, lone_rooms: bool = False, lone_min_score: float = 0.2,
    lone_score: float = 0.55, corridor_rooms: bool = False, corridor_min_score: float = 0.2,
    corridor_score: float = 0.55, corridor_min_length_m: float = 0.0, closed_doors: bool = True,
    closed_min_step_m: float = 0.02, closed_face_quantile: float = 0.35, **gap_kwargs,
) -> Segmentation:
    """``seg`` with its doorways confirmed or added from the wall gaps between its rooms (a new
    Segmentation; ``seg`` is unchanged). ``gap_kwargs`` go to :func:`find_gaps`.

    one_per_pair: a gap is added only between two rooms that no doorway (scoring at least
    ``room_score``) joins yet, and at most one (the widest) per pair: the geometry fills in the
    missing link between two rooms, it does not put a second door into a wall that has one.

    confirm_iou: a predicted doorway is confirmed only when its mask and the gap's overlap this
    much (IoU); a stray detection that merely touches a gap is left as it is. When every detection
    touching the gap scores below ``room_score`` (the operating score: they are dropped later), the
    gap is judged as one no doorway overlaps, so a faint stray does not hide a door.

    lone_rooms, lone_min_score, lone_score: see :func:`link_lone_rooms`; corridor_rooms,
    corridor_min_score, corridor_score, corridor_min_length_m: see :func:`link_corridor_rooms`
    (the two run last).

    closed_doors: closed doors found in the scan's door band (``raster.band_xy``; see
    :mod:`questmaps.segment.closed_doors`, ``closed_min_step_m`` and ``closed_face_quantile`` are
    its ``min_step_m`` and ``face_quantile``) are confirmed or added as the gaps are. A raster
    without a door band (one read back from a rasterize stage's files alone) has none."""
    rooms = [r for r in seg.rooms if r.score >= room_score]
    gaps = find_gaps(raster, [r.mask for r in rooms], [r.room_id for r in rooms], **gap_kwargs)
    doors = []
    band = getattr(raster, "band_xy", None)
    if closed_doors and band is not None and len(rooms) >= 2:
        doors = find_closed_doors(band, raster.grid, [r.mask for r in rooms], [r.room_id for r in rooms],
                                  band_m=gap_kwargs.get("band_m", 0.4), margin_m=gap_kwargs.get("margin_m", 0.15),
                                  min_step_m=closed_min_step_m, face_quantile=closed_face_quantile)
    place = dict(room_score=room_score, add_score=add_score, confirm_score=confirm_score, add=add,
                 confirm=confirm, confirm_iou=confirm_iou, one_per_pair=one_per_pair)
    out = seg
    for label, found in (("doorways from wall gaps", gaps), ("closed doors from the scan", doors)):
        out, added, confirmed = _place_gaps(out, rooms, found, **place)
        if found:
            out.notes.append(f"{label}: {added} added, {confirmed} confirmed")
    out = replace(out, method=seg.method + "+gaps", notes=list(out.notes))
    if lone_rooms:
        out = link_lone_rooms(out, room_score=room_score, min_score=lone_min_score, score=lone_score)
    if corridor_rooms:
        out = link_corridor_rooms(out, room_score=room_score, min_score=corridor_min_score, score=corridor_score,
                                  min_length_m=corridor_min_length_m)
    return out


def _place_gaps(seg: Segmentation, rooms, gaps: list[Gap], *, room_score: float, add_score: float,
                confirm_score: float, add: bool, confirm: bool, confirm_iou: float,
                one_per_pair: bool) -> tuple[Segmentation, int, int]:
    """``seg`` with ``gaps`` confirming the predicted doorways they overlap or added as doorways
    (see :func:`add_geometric_doorways`); returns it with the counts added and confirmed."""
    if not gaps:
        return seg, 0, 0
    transitions = list(seg.transitions)
    confirmed = added = 0
    used: set[int] = set()
    linked = _linked_pairs(transitions, rooms, min_score=room_score) if one_per_pair else set()
    for g in sorted(gaps, key=lambda g: -g.width_m):
        hits = [k for k, t in enumerate(transitions) if (t.mask & g.mask).any()]
        if hits:
            k = max(hits, key=lambda k: transitions[k].score)
            inter = np.count_nonzero(transitions[k].mask & g.mask)
            iou = inter / max(np.count_nonzero(transitions[k].mask | g.mask), 1)
            if not confirm or iou < confirm_iou:
                if transitions[k].score >= room_score:
                    continue
                hits = []  # only faint strays touch it: added below like an untouched gap
        if hits:
            t = transitions[k]
            if k not in used:
                transitions[k] = TransitionInstance(
                    transition_id=t.transition_id, level=t.level, mask=t.mask, polygon=t.polygon,
                    score=max(t.score, confirm_score), room_a=g.room_a, room_b=g.room_b)
                used.add(k)
                confirmed += 1
            continue
        if not add or frozenset((g.room_a, g.room_b)) in linked:
            continue
        linked.add(frozenset((g.room_a, g.room_b)))
        transitions.append(TransitionInstance(
            transition_id=len(transitions), level=seg.level, mask=g.mask,
            polygon=mask_to_polygon(g.mask, seg.grid), score=add_score, room_a=g.room_a, room_b=g.room_b))
        used.add(len(transitions) - 1)
        added += 1
    out = Segmentation(grid=seg.grid, level=seg.level, rooms=list(seg.rooms), transitions=transitions,
                       method=seg.method, notes=list(seg.notes))
    if added and rooms:
        _relink_unlinked(out, rooms)
    return out, added, confirmed


def link_corridor_rooms(seg: Segmentation, *, room_score: float = 0.5, min_score: float = 0.2,
                        score: float = 0.55, min_elongation: float = 3.0,
                        min_length_m: float = 0.0) -> Segmentation:
    """``seg`` with a doorway between each corridor and each room beside it that no doorway joins
    to it yet, where the network saw one faintly (a new Segmentation; ``seg`` is unchanged).

    A corridor is a kept room (scoring at least ``room_score``) at least ``min_elongation`` times
    as long as it is wide (``questmaps.segment.corridors``); a room beside it is a kept room that is
    no corridor. For each such pair that no kept doorway joins, the highest-scoring transition in
    [``min_score``, ``room_score``) that joins the two (its ``room_a`` / ``room_b``, else the two
    rooms its mask touches most) and overlaps no kept doorway is kept, scored ``score``. The rooms
    along a corridor are what it serves: an office, a classroom, a washroom opens into it, and the
    door the network finds faintest there is the closed one. A corridor shorter than
    ``min_length_m`` along its centre line (its area over its width) is left out: a house's
    hallway of a few metres is often passed by a room entered from elsewhere; the rooms along an
    office's long corridor open into it."""
    from questmaps.segment.corridors import width_length

    rooms = [r for r in seg.rooms if r.score >= room_score and r.mask.any()]
    if len(rooms) < 2:
        return seg
    cell = seg.grid.cell
    masks, ids = [r.mask for r in rooms], [r.room_id for r in rooms]
    corridor = {}
    for r in rooms:
        rows, cols = np.flatnonzero(r.mask.any(1)), np.flatnonzero(r.mask.any(0))
        box = r.mask[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
        width, length = width_length(box, cell)
        corridor[r.room_id] = length >= min_elongation * width and length >= min_length_m
    if not any(corridor.values()):
        return seg
    transitions = list(seg.transitions)
    doors = np.zeros(seg.grid.shape, bool)
    linked: set[frozenset] = set()
    pairs: list[tuple[int | None, int | None]] = []
    for t in transitions:
        a, b = (t.room_a, t.room_b) if t.room_b is not None else link_transition(t.mask, masks, ids)
        pairs.append((a, b))
        if t.score >= room_score:
            doors |= t.mask
            if a is not None and b is not None:
                linked.add(frozenset((a, b)))
    best: dict[frozenset, int] = {}
    for k, t in enumerate(transitions):
        a, b = pairs[k]
        if not (min_score <= t.score < room_score) or a not in corridor or b not in corridor:
            continue
        if corridor[a] == corridor[b] or frozenset((a, b)) in linked or (t.mask & doors).any():
            continue
        key = frozenset((a, b))
        if key not in best or t.score > transitions[best[key]].score:
            best[key] = k
    if not best:
        return seg
    for key, k in best.items():
        t = transitions[k]
        a, b = sorted(key)
        transitions[k] = TransitionInstance(transition_id=t.transition_id, level=t.level, mask=t.mask,
                                            polygon=t.polygon, score=score, room_a=a, room_b=b)
    notes = [*seg.notes, f"doorways into corridors: {len(best)} kept from the network's candidates"]
    return Segmentation(grid=seg.grid, level=seg.level, rooms=list(seg.rooms), transitions=transitions,
                        method=seg.method, notes=notes)


def link_lone_rooms(seg: Segmentation, *, room_score: float = 0.5, min_score: float = 0.2,
                    score: float = 0.55) -> Segmentation:
    """``seg`` with a doorway for each room that no doorway joins to another room (a new
    Segmentation; ``seg`` is unchanged).

    Rooms and joining doorways count when they score at least ``room_score`` (the operating
    threshold). For each lone room, the highest-scoring transition in [``min_score``,
    ``room_score``) that the network put on its border (its ``room_a`` / ``room_b``, else the
    rooms its mask touches) is kept and scored ``score``. It is linked to the lone room and to
    the room on its other side when that room is kept too; otherwise (the neighbour itself is
    one of the network's faint detections, as a corridor it could not make out) it touches the
    lone room only. A room with no candidate stays lone (an unscanned neighbour, a doorway the
    network did not see at all)."""
    rooms = [r for r in seg.rooms if r.score >= room_score]
    if len(rooms) < 2:
        return seg
    masks, ids = [r.mask for r in rooms], [r.room_id for r in rooms]
    kept = set(ids)
    transitions = list(seg.transitions)
    pairs = []
    linked: set[int] = set()
    for t in transitions:
        a, b = (t.room_a, t.room_b) if t.room_b is not None else link_transition(t.mask, masks, ids)
        pairs.append({x for x in (a, b) if x is not None})
        if t.score >= room_score and len(pairs[-1] & kept) == 2:
            linked.update(pairs[-1])
    promoted = 0
    for r in rooms:
        if r.room_id in linked:
            continue
        candidates = [k for k, t in enumerate(transitions)
                      if r.room_id in pairs[k] and min_score <= t.score < room_score]
        if not candidates:
            continue
        k = max(candidates, key=lambda k: transitions[k].score)
        t = transitions[k]
        other = [x for x in pairs[k] - {r.room_id} if x in kept]
        a, b = (min(r.room_id, other[0]), max(r.room_id, other[0])) if other else (r.room_id, None)
        transitions[k] = TransitionInstance(transition_id=t.transition_id, level=t.level, mask=t.mask,
                                            polygon=t.polygon, score=score, room_a=a, room_b=b)
        linked.update(x for x in (a, b) if x is not None)
        promoted += 1
    if not promoted:
        return seg
    notes = [*seg.notes, f"doorways of lone rooms: {promoted} kept from the network's candidates"]
    return Segmentation(grid=seg.grid, level=seg.level, rooms=list(seg.rooms), transitions=transitions,
                        method=seg.method, notes=notes)


def _linked_pairs(transitions, rooms, *, min_score: float) -> set[frozenset]:
    """The room pairs the doorways scoring at least ``min_score`` already join."""
    masks, ids = [r.mask for r in rooms], [r.room_id for r in rooms]
    pairs = set()
    for t in transitions:
        if t.score < min_score:
            continue
        a, b = (t.room_a, t.room_b) if t.room_b is not None else link_transition(t.mask, masks, ids)
        if a is not None and b is not None:
            pairs.add(frozenset((a, b)))
    return pairs


def _relink_unlinked(seg: Segmentation, rooms) -> None:
    masks, ids = [r.mask for r in rooms], [r.room_id for r in rooms]
    for k, t in enumerate(seg.transitions):
        if t.room_b is None:
            a, b = link_transition(t.mask, masks, ids)
            seg.transitions[k] = TransitionInstance(t.transition_id, t.level, t.mask, t.polygon, t.score, a, b)


@dataclass
class GapDoorwaySegmenter:
    """A segmenter whose doorways are confirmed / added from wall gaps (``add_geometric_doorways``).

    inner: the segmenter that finds the rooms (and doorways); settings: ``DoorwaysConfig`` fields.
    keep_above: when set, rooms and doorways scoring under it are dropped after the doorways are
    made: ``build_segmenter`` lowers the network's floor to ``lone_min_score`` so that lone rooms
    have candidates, and this restores the operating threshold.
    doorways: whether the doorway steps run (False: only the corridor pieces are joined).
    corridors: ``CorridorsConfig`` fields; when given (and enabled), corridor pieces are joined
    first (``questmaps.segment.corridors``).
    """

    inner: object
    settings: dict
    keep_above: float | None = None
    doorways: bool = True
    corridors: dict | None = None

    @property
    def name(self) -> str:
        inner = getattr(self.inner, "name", "segmenter")
        return f"{inner}+gaps" if self.doorways else f"{inner}+corridors"

    def describe_parts(self) -> list[str]:
        inner = getattr(self.inner, "describe_parts", None)
        parts = inner() if callable(inner) else [getattr(self.inner, "name", "segmenter")]
        on = bool(self.corridors and self.corridors.get("enabled", True))
        joined = ["corridor pieces joined"] if on else []
        joined += ["corridors filled in"] if on and self.corridors.get("fill", False) else []
        if not self.doorways:
            return [*parts, *joined]
        lone = ["closed doors from the scan"] if self.settings.get("closed_doors", True) else []
        lone += ["doorways of lone rooms"] if self.settings.get("lone_rooms") else []
        lone += ["doorways into corridors"] if self.settings.get("corridor_rooms") else []
        return [*parts, *joined, "doorways from wall gaps", *lone]

    def describe(self) -> str:
        return f"maskrcnn ({', '.join(self.describe_parts())})"

    @property
    def network(self):
        return getattr(self.inner, "network", self.inner)

    def segment(self, raster: Raster) -> Segmentation:
        seg = self.inner.segment(raster)
        if self.corridors and self.corridors.get("enabled", True):
            from questmaps.segment.corridors import fill_corridors, join_corridor_pieces

            c = {k: v for k, v in self.corridors.items() if k != "enabled" and not k.startswith("fill")}
            room_score = float(self.settings.get("room_score", 0.5))
            seg = join_corridor_pieces(seg, room_score=room_score, **c)
            if self.corridors.get("fill", False):
                f = {k[len("fill_"):]: v for k, v in self.corridors.items() if k.startswith("fill_")}
                seg = fill_corridors(seg, raster, room_score=room_score, contact_m=c.get("contact_m", 1.0),
                                     min_elongation=c.get("min_elongation", 3.0), **f)
        s = dict(self.settings)
        s.pop("enabled", None)
        out = add_geometric_doorways(seg, raster, **s) if self.doorways else seg
        if self.keep_above is not None:
            out = replace(out, rooms=[r for r in out.rooms if r.score >= self.keep_above],
                          transitions=[t for t in out.transitions if t.score >= self.keep_above])
        return out
