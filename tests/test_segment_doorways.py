"""Doorways from wall gaps and stitching of tile-cut instances: tiny synthetic rasters."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import box

from questmaps.raster.grid import GridSpec, Raster
from questmaps.segment.doorways import GapDoorwaySegmenter, add_geometric_doorways, find_gaps
from questmaps.segment.maskrcnn.stitch import stitch_pieces
from questmaps.segment.types import RoomInstance, Segmentation, TransitionInstance

CELL = 0.05


def _raster(gap_m: float | None, *, seen: bool = True, h: int = 80, w: int = 120):
    """Two rooms left/right of a 0.15 m wall at columns 58-60 (every 3rd cell of it scanned in
    the floor slice, as a sparse scan), a gap of ``gap_m`` centred in it."""
    grid = GridSpec(0.0, 0.0, CELL, w, h)
    o_floor = np.zeros((h, w), bool)
    o_floor[5:75, 58:61] = True
    o_floor[5:75:3, 58] = False  # holes: sparse hits
    density = np.full((h, w), 0.01, np.float32)
    if gap_m is not None:
        n = int(round(gap_m / CELL))
        r0 = 40 - n // 2
        o_floor[r0:r0 + n, 58:61] = False
        if not seen:
            density[r0:r0 + n, 57:62] = 0.0
    left = np.zeros((h, w), bool)
    left[5:75, 5:58] = True
    right = np.zeros((h, w), bool)
    right[5:75, 61:115] = True
    r = Raster(density=density, o_ceiling=np.zeros((h, w), bool), o_floor=o_floor, grid=grid, level=0,
               floor_z=0.0, ceiling_z=2.6)
    return r, [left, right]


def _seg(masks, transitions=()):
    rooms = [RoomInstance(room_id=k, level=0, mask=m, polygon=box(0, 0, 1, 1), score=0.9) for k, m in enumerate(masks)]
    return Segmentation(grid=GridSpec(0.0, 0.0, CELL, 120, 80), level=0, rooms=rooms, transitions=list(transitions))


def test_door_width_gap_is_a_doorway_between_the_two_rooms():
    r, masks = _raster(0.9)
    gaps = find_gaps(r, masks, [3, 7])
    assert len(gaps) == 1
    g = gaps[0]
    assert (g.room_a, g.room_b) == (3, 7)
    assert 0.7 <= g.width_m <= 1.0
    rows = np.flatnonzero(g.mask.any(1))
    assert 38 - 9 <= rows[0] and rows[-1] <= 40 + 9
    cols = np.flatnonzero(g.mask.any(0))
    assert cols[0] >= 58 - 5 and cols[-1] <= 60 + 5  # reaches ~0.15 m into each room


@pytest.mark.parametrize("gap_m", [None, 0.25, 3.0])
def test_no_doorway_without_a_door_width_gap(gap_m):
    r, masks = _raster(gap_m)
    assert find_gaps(r, masks, [0, 1]) == []


def test_unscanned_gap_is_no_doorway():
    r, masks = _raster(0.9, seen=False)
    assert find_gaps(r, masks, [0, 1]) == []


def test_empty_and_single_room():
    r, masks = _raster(0.9)
    assert find_gaps(r, [], []) == []
    assert find_gaps(r, masks[:1], [0]) == []
    assert find_gaps(r, [np.zeros_like(masks[0]), masks[1]], [0, 1]) == []


def test_add_and_confirm():
    r, masks = _raster(0.9)
    added = add_geometric_doorways(_seg(masks), r)
    assert len(added.transitions) == 1
    t = added.transitions[0]
    assert (t.room_a, t.room_b) == (0, 1) and t.score == pytest.approx(0.6)
    # a faint predicted doorway on the gap is confirmed, relinked, not duplicated
    m = np.zeros((80, 120), bool)
    m[36:44, 55:64] = True
    faint = TransitionInstance(transition_id=0, level=0, mask=m, polygon=box(0, 0, 1, 1), score=0.2)
    out = add_geometric_doorways(_seg(masks, [faint]), r)
    assert len(out.transitions) == 1
    assert out.transitions[0].score == pytest.approx(0.7) and out.transitions[0].room_b == 1
    assert add_geometric_doorways(_seg(masks, [faint]), r, confirm=False).transitions[0].score == 0.2
    # the wrapper
    class Inner:
        def segment(self, raster):
            return _seg(masks)

    seg = GapDoorwaySegmenter(Inner(), {"enabled": True, "add_score": 0.55}).segment(r)
    assert seg.transitions[0].score == pytest.approx(0.55)


def test_a_faint_stray_touching_a_gap_does_not_hide_it():
    r, masks = _raster(0.9)
    m = np.zeros((80, 120), bool)
    m[43:50, 50:66] = True  # overlaps the gap's lower edge only: IoU well below confirm_iou
    stray = TransitionInstance(transition_id=0, level=0, mask=m, polygon=box(0, 0, 1, 1), score=0.3)
    out = add_geometric_doorways(_seg(masks, [stray]), r)
    assert [t.score for t in out.transitions] == [pytest.approx(0.3), pytest.approx(0.6)]
    assert (out.transitions[1].room_a, out.transitions[1].room_b) == (0, 1)
    # a doorway kept at the operating score there is the network's: no second door beside it
    kept = TransitionInstance(transition_id=0, level=0, mask=m, polygon=box(0, 0, 1, 1), score=0.8)
    assert len(add_geometric_doorways(_seg(masks, [kept]), r).transitions) == 1


def test_stitch_joins_a_corridor_cut_by_tiles_and_drops_cut_copies():
    h, w = 20, 100
    corridor = np.zeros((h, w), np.float32)
    corridor[8:12, 2:98] = 1.0
    a, b = corridor.copy(), corridor.copy()
    a[:, 60:] = 0  # tile 1 covers columns 0-60
    b[:, :40] = 0  # tile 2 covers columns 40-100
    probs = np.stack([a, b])
    labels = np.array([1, 1])
    scores = np.array([0.9, 0.7], np.float32)
    boxes = np.array([[2, 8, 60, 12], [40, 8, 98, 12]], np.float32)
    windows = np.array([[0, 20, 0, 60], [0, 20, 40, 100]])
    sl, ss, sp, sb = stitch_pieces(labels, scores, probs, boxes, windows, whole_masks=[], whole_labels=np.array([]))
    assert len(sl) == 1 and (sp[0] > 0.5).sum() == (corridor > 0.5).sum()
    assert 0.7 < ss[0] < 0.9 and sb[0].tolist() == [2, 8, 98, 12]
    # another class does not join; a piece a whole instance covers is dropped
    sl, *_ = stitch_pieces(np.array([1, 2]), scores, probs, boxes, windows, whole_masks=[], whole_labels=np.array([]))
    assert len(sl) == 2
    sl, *_ = stitch_pieces(labels[:1], scores[:1], probs[:1], boxes[:1], windows[:1],
                           whole_masks=[corridor > 0.5], whole_labels=np.array([1]))
    assert len(sl) == 0
    empty = stitch_pieces(np.zeros(0, np.int64), np.zeros(0, np.float32), np.zeros((0, h, w), np.float32),
                          np.zeros((0, 4), np.float32), np.zeros((0, 4), np.int64), whole_masks=[],
                          whole_labels=np.array([]))
    assert len(empty[0]) == 0


def test_a_gap_under_a_lintel_is_left_to_the_network():
    """A floor-slice gap where the ceiling slice shows the wall going on above it (a door with a
    lintel, or furniture hiding the wall at floor height) is not added; an opening from floor to
    ceiling is."""
    r, masks = _raster(0.9)
    o_ceiling = np.zeros_like(r.o_floor)
    o_ceiling[5:75, 58:61] = True  # the wall's head, over the gap as well
    covered = Raster(density=r.density, o_ceiling=o_ceiling, o_floor=r.o_floor, grid=r.grid, level=0,
                     floor_z=0.0, ceiling_z=2.6)
    assert find_gaps(covered, masks, [0, 1], max_lintel_share=0.5) == []
    assert len(find_gaps(covered, masks, [0, 1], max_lintel_share=1.0)) == 1
    open_head = o_ceiling.copy()
    open_head[31:49, 58:61] = False  # the opening reaches the ceiling
    opened = Raster(density=r.density, o_ceiling=open_head, o_floor=r.o_floor, grid=r.grid, level=0,
                    floor_z=0.0, ceiling_z=2.6)
    assert len(find_gaps(opened, masks, [0, 1], max_lintel_share=0.5)) == 1
