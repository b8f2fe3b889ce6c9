"""A segmenter that returns the ground-truth rooms and doorways of a scene as a ``Segmentation``.

It stands in for a trained model where the question is not segmentation: the paper's "GT room
masks + our labeling" row, tests of the later stages, and pipeline checks on synthetic houses.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from questmaps.raster.grid import Raster
from questmaps.scene import RoomGT, TransitionGT
from questmaps.segment.polygons import polygon_to_mask
from questmaps.segment.types import RoomInstance, Segmentation, TransitionInstance


class GTSegmenter:
    """``segment(raster)`` -> the GT rooms/transitions of ``raster.level``, masks drawn on its grid.

    rooms / transitions: ground truth (world XY metres). Room and transition ids are kept, so GT
    and prediction can be compared id for id; scores are 1.
    """

    name = "gt"

    def describe(self) -> str:
        return "gt (ground-truth rooms)"

    def __init__(
        self, *, rooms: Sequence[RoomGT], transitions: Sequence[TransitionGT] = ()
    ) -> None:
        self.rooms = list(rooms)
        self.transitions = list(transitions)

    def segment(self, raster: Raster) -> Segmentation:
        grid = raster.grid
        rooms = []
        taken = np.zeros(grid.shape, bool)
        for r in self.rooms:
            if r.level != raster.level:
                continue
            mask = (
                polygon_to_mask(r.polygon, grid) & ~taken
            )  # GT rooms may touch; cells stay disjoint
            taken |= mask
            rooms.append(RoomInstance(r.room_id, r.level, mask, r.polygon, 1.0))
        transitions = [
            TransitionInstance(
                t.transition_id,
                t.level,
                polygon_to_mask(t.polygon, grid),
                t.polygon,
                1.0,
                t.room_a,
                t.room_b,
            )
            for t in self.transitions
            if t.level == raster.level
        ]
        return Segmentation(
            grid=grid,
            level=raster.level,
            rooms=rooms,
            transitions=transitions,
            method="gt",
            notes=["ground-truth rooms and doorways"],
        )
