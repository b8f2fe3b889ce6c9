"""Rooms from one network, doorways from a second one that looks at the raster's own cell size.

The room network sees a large level shrunk to ``segmenter.max_cell_m`` (0.1 m) so that a corridor or
an open-plan office fits its 256 px window whole; a 0.9 m door is then 9 px wide and its wall one or
two. The doorway network (``segmenter.doorway_network``) is the same architecture fine-tuned on
256 px crops at the raster's 0.05 m cells (12.8 m windows, tiled and stitched at inference). It
finds doorways better and rooms worse (rooms larger than a window come out in pieces), so each
network gives what it is good at: :class:`TwoScaleSegmenter` keeps the rooms of the first and the
transitions of the second. The transitions' room links are recomputed by what runs after it (the
corridor joins, the wall-gap doorways and the lone rooms of ``questmaps.segment.doorways``).

Measured with ``questmaps evaluate-segmenter DIR --segmenter maskrcnn``, without -> with (README,
"Doorways come from a second network"): doorway AP on 24 fresh houses 0.863 -> 0.904, on 4 ring
office floors of a plan kept out of training 0.588 -> 0.673 (recall 0.580 -> 0.692, precision
0.703 -> 0.663), on the test houses 0.896 either way (F1 0.883 -> 0.887); rooms unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from questmaps.raster.grid import Raster
from questmaps.segment.types import Segmentation


@dataclass
class TwoScaleSegmenter:
    """``rooms`` segments the rooms, ``doorways`` the transitions (both segmenters of one raster)."""

    rooms: object
    doorways: object
    doorway_checkpoint: str = ""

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
        transitions = [replace(t, transition_id=k, room_a=None, room_b=None) for k, t in enumerate(doors.transitions)]
        notes = [*rooms.notes, f"doorways: {len(transitions)} from the doorway network"]
        return Segmentation(grid=rooms.grid, level=rooms.level, rooms=list(rooms.rooms), transitions=transitions,
                            method=rooms.method + "+doorway-net", notes=notes)
