"""Rooms from one network, doorways from a second one that looks at the raster's own cell size.

The room network sees a large level shrunk to ``segmenter.max_cell_m`` (0.1 m) so that a corridor or
an open-plan office fits its 256 px window whole; a 0.9 m door is then 9 px wide and its wall one or
two. The doorway network (``segmenter.doorway_network``) is the same architecture fine-tuned on
256 px crops at the raster's 0.05 m cells (12.8 m windows, in overlapping tiles at inference). It
finds doorways better and rooms worse (rooms larger than a window come out in pieces), so each
network gives what it is good at: :class:`TwoScaleSegmenter` keeps the rooms of the first and the
transitions of the second. Each transition scoring at least ``link_score`` (the operating score) is
linked to the two rooms it touches most among those scoring at least as much
(``questmaps.segment.polygons.link_transition``): a doorway linked to a faint room that is dropped
later would join nothing, and the wall-gap step would take its pair for unlinked and add a second
door. Fainter candidates stay unlinked; the steps after it (the corridor joins, the wall-gap
doorways and the lone rooms of ``questmaps.segment.doorways``) link what they raise.

Measured with ``questmaps evaluate-segmenter DIR --segmenter maskrcnn``, without -> with (README,
"Doorways come from a second network"): doorway AP on 24 fresh houses 0.877 -> 0.912, on 4 ring
office floors of a plan kept out of training 0.586 -> 0.699 (recall 0.562 -> 0.692, precision
0.679 -> 0.658), on the test houses 0.895 -> 0.896 (F1 0.877 -> 0.887); rooms unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from questmaps.raster.grid import Raster
from questmaps.segment.polygons import link_transition
from questmaps.segment.types import Segmentation


@dataclass
class TwoScaleSegmenter:
    """``rooms`` segments the rooms, ``doorways`` the transitions (both segmenters of one raster)."""

    rooms: object
    doorways: object
    doorway_checkpoint: str = ""
    link_score: float = 0.0  # doorways scoring at least this link to rooms scoring at least this

    @property
    def name(self) -> str:
        return getattr(self.rooms, "name", "segmenter")

    @property
    def network(self):
        return getattr(self.rooms, "network", self.rooms)

    def describe_parts(self) -> list[str]:
        inner = getattr(self.rooms, "describe_parts", None)
        parts = inner() if callable(inner) else [self.name]
        return [*parts, f"doorways from {self.doorway_checkpoint or 'a second network'} at the raster's cell size"]

    def describe(self) -> str:
        return f"maskrcnn ({', '.join(self.describe_parts())})"

    def segment(self, raster: Raster) -> Segmentation:
        rooms = self.rooms.segment(raster)
        doors = self.doorways.segment(raster)
        kept = [r for r in rooms.rooms if r.score >= self.link_score]
        masks, ids = [r.mask for r in kept], [r.room_id for r in kept]
        transitions = []
        for k, t in enumerate(doors.transitions):
            # faint candidates (below link_score) stay unlinked: the map drops them unless a later
            # step raises them, and that step links what it raises
            a, b = link_transition(t.mask, masks, ids) if t.score >= self.link_score else (None, None)
            transitions.append(replace(t, transition_id=k, room_a=a, room_b=b))
        unlinked = sum(t.room_b is None and t.score >= self.link_score for t in transitions)
        notes = [n for n in rooms.notes if "touch fewer than two predicted rooms" not in n]
        notes.append(f"doorways: {len(transitions)} from the doorway network"
                     + (f", {unlinked} touching fewer than two rooms" if unlinked else ""))
        return Segmentation(grid=rooms.grid, level=rooms.level, rooms=list(rooms.rooms), transitions=transitions,
                            method=rooms.method + "+doorway-net", notes=notes)
