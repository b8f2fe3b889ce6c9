"""Mask R-CNN rooms and doorways, with the geometric segmenter filling in what the network left out.

The compact Mask R-CNN misses rooms it has few examples of at its input resolution (long thin
hallways, small closets); a missed hallway also leaves the doorways into it linked to one room
only, so routes break. The training-free geometric segmenter finds such regions of observed
floor between walls. Here the part of a geometric room that no Mask R-CNN room claims (opened
with a disk of ``open_m``, its largest piece, at least ``min_room_m2``) joins as a room of its own
(rooms stay disjoint), scored by the geometric score times ``score_scale`` (it ranks below the
network's confident rooms). A geometric room that merged a hallway with the bedroom the network
did find thus still gives the hallway.
Geometric doorways with a lintel join likewise when no predicted transition overlaps them.
Transitions are then linked to the two rooms they join again.

Whether this helps is measured, not assumed: ``dvc repro evaluate_hybrid`` (metrics JSON beside
the Mask R-CNN and geometric ones). The defaults were chosen on the validation houses with the
first compact model (rooms only: adding geometric doorways raised transition AP there but
lowered transition F1; the unclaimed remainder rather than whole uncovered rooms: room F1 0.836
vs 0.829, AP 0.828 vs 0.820; an opening radius of 0.5 m scored alike but erases hallways under
1 m wide, 0.3 m keeps them). With the shipped model, test-time augmentation and levels turned
onto their walls' axes, the fill-in adds more false rooms than it finds on the test houses (room
AP 0.957 vs 0.967, F1 0.966 vs 0.968; ``dvc repro evaluate_hybrid evaluate_tta``), so
``questmaps map`` uses the Mask R-CNN alone by default; ``--segmenter hybrid`` is there for maps
where recall matters more (routes through missed hallways).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from questmaps.errors import InputError
from questmaps.raster.grid import Raster
from questmaps.segment.polygons import largest_component, link_transition, mask_to_polygon
from questmaps.segment.types import RoomInstance, Segmentation, TransitionInstance


@dataclass
class HybridSegmenter:
    """``network``: a segmenter (``MaskRCNNSegmenter``); ``geometric``: a ``GeometricSegmenter``.

    max_covered: a geometric room joins when at most this share of its cells is in network rooms.
    min_room_m2: the least unclaimed area (m^2) a joining room keeps.
    score_scale: joining rooms and doorways score their geometric score times this.
    add_doors: also add geometric doorways with a lintel that no predicted transition overlaps.
    open_m: the unclaimed part of a geometric room is opened with a disk of this radius (m) and
        its largest piece kept, so slivers along the network rooms' edges do not become rooms.
    """

    network: object
    geometric: object
    max_covered: float = 1.0
    min_room_m2: float = 3.0
    score_scale: float = 0.5
    add_doors: bool = False
    open_m: float = 0.3

    @property
    def name(self) -> str:
        return f"hybrid({getattr(self.network, 'name', 'network')}+geometric)"

    def describe(self) -> str:
        inner = getattr(self.network, "describe_parts", None)
        parts = inner() if callable(inner) else [getattr(self.network, "name", "network")]
        return f"hybrid ({', '.join(parts)} + geometric fill-in)"

    def segment(self, raster: Raster) -> Segmentation:
        seg = self.network.segment(raster)
        try:
            geo = self.geometric.segment(raster)
        except InputError as exc:  # nothing the geometric segmenter can add (no free floor region)
            seg.notes.append(f"geometric fill-in skipped: {exc}")
            return seg
        return merge_segmentations(seg, geo, max_covered=self.max_covered, min_room_m2=self.min_room_m2,
                                   score_scale=self.score_scale, add_doors=self.add_doors, open_m=self.open_m,
                                   method=self.name)


def _disk(radius: int) -> np.ndarray:
    y, x = np.ogrid[-radius : radius + 1, -radius : radius + 1]
    return x * x + y * y <= radius * radius


def merge_segmentations(
    seg: Segmentation, geo: Segmentation, *, max_covered: float, min_room_m2: float, score_scale: float,
    method: str, add_doors: bool = True, open_m: float = 0.0,
) -> Segmentation:
    """``seg`` plus the rooms and doorways of ``geo`` it lacks (see the module doc); same grid.
    A new Segmentation: neither input is changed."""
    if seg.grid != geo.grid:
        raise InputError("hybrid segmenter: the two segmentations are on different grids")
    grid = seg.grid
    claimed = np.zeros(grid.shape, bool)
    for r in seg.rooms:
        claimed |= r.mask
    rooms = list(seg.rooms)
    min_cells = min_room_m2 / (grid.cell * grid.cell)
    added = 0
    radius = int(round(open_m / grid.cell))
    disk = _disk(radius) if radius > 0 else None
    for g in sorted(geo.rooms, key=lambda r: -r.score):
        n = int(g.mask.sum())
        if n == 0 or (g.mask & claimed).sum() > max_covered * n:
            continue
        m = g.mask & ~claimed
        if disk is not None:  # slivers along the network rooms' edges are no rooms
            m = ndimage.binary_opening(m, structure=disk)
        m = largest_component(m)
        if m.sum() < min_cells:
            continue
        rooms.append(RoomInstance(room_id=len(rooms), level=seg.level, mask=m,
                                  polygon=mask_to_polygon(m, grid), score=float(g.score) * score_scale))
        claimed |= m
        added += 1
    doors = [(t.mask, t.polygon, t.score) for t in seg.transitions]
    for t in geo.transitions if add_doors else []:
        if t.score >= 0.9 and not any((t.mask & d).any() for d, _, _ in doors):
            doors.append((t.mask, t.polygon, float(t.score) * score_scale))
    masks, ids = [r.mask for r in rooms], [r.room_id for r in rooms]
    transitions = []
    for mask, polygon, score in doors:
        a, b = link_transition(mask, masks, ids)
        transitions.append(TransitionInstance(transition_id=len(transitions), level=seg.level, mask=mask,
                                              polygon=polygon, score=score, room_a=a, room_b=b))
    notes = [n for n in seg.notes if "touch fewer than two" not in n]
    if added:
        notes.append(f"{added} room(s) added by the geometric segmenter where the network found none")
    unlinked = sum(t.room_b is None for t in transitions)
    if unlinked:
        notes.append(f"{unlinked} transition(s) touch fewer than two predicted rooms")
    return Segmentation(grid=grid, level=seg.level, rooms=rooms, transitions=transitions, method=method,
                        notes=notes)
