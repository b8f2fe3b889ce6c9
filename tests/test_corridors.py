"""Corridor pieces joined into one room (questmaps.segment.corridors)."""

import dataclasses
from pathlib import Path

import numpy as np

from questmaps.raster.grid import GridSpec
from questmaps.segment.corridors import join_corridor_pieces
from questmaps.segment.types import RoomInstance, Segmentation, TransitionInstance

GRID = GridSpec(origin_x=0.0, origin_y=0.0, cell=0.1, width=180, height=60)


def _room(rid, rows, cols, score):
    m = np.zeros(GRID.shape, bool)
    m[rows[0]:rows[1], cols[0]:cols[1]] = True
    return RoomInstance(room_id=rid, level=0, mask=m, polygon=None, score=score)


def _door(tid, a, b):
    return TransitionInstance(transition_id=tid, level=0, mask=np.zeros(GRID.shape, bool), polygon=None,
                              score=0.9, room_a=a, room_b=b)


def test_a_corridor_in_three_pieces_becomes_one_room():
    # a 1.5 m wide corridor along x in three touching 6 m pieces (faint, confident, faint), an
    # office below it
    rooms = [_room(0, (40, 55), (0, 60), 0.3), _room(1, (40, 55), (60, 120), 0.8),
             _room(2, (40, 55), (120, 180), 0.2), _room(3, (0, 38), (0, 40), 0.95)]
    seg = Segmentation(grid=GRID, level=0, rooms=rooms, transitions=[_door(0, 0, 3), _door(1, 1, 2)], method="t")
    out = join_corridor_pieces(seg, room_score=0.5)
    assert sorted(r.room_id for r in out.rooms) == [1, 3]
    corridor = next(r for r in out.rooms if r.room_id == 1)
    assert corridor.mask.sum() == 15 * 180 and corridor.score == 0.8
    assert not (corridor.mask & rooms[3].mask).any()  # the office is left as it was
    # doorways that named a piece name the corridor; one between two pieces joins it alone
    assert [(t.room_a, t.room_b) for t in out.transitions] == [(1, 3), (1, None)]
    assert any("corridor pieces: 3 joined into 1" in n for n in out.notes)
    assert len(seg.rooms) == 4  # the input is unchanged


def test_rooms_are_left_apart_when_any_condition_fails():
    # two confident pieces: the network said two rooms
    both = [_room(0, (40, 55), (0, 90), 0.9), _room(1, (40, 55), (90, 180), 0.8)]
    seg = Segmentation(grid=GRID, level=0, rooms=both, method="t")
    assert join_corridor_pieces(seg) is seg
    # a faint square room beside a corridor: not a corridor piece
    square = [_room(0, (40, 55), (0, 90), 0.9), _room(1, (30, 55), (90, 115), 0.3)]
    assert join_corridor_pieces(Segmentation(grid=GRID, level=0, rooms=square, method="t")).rooms == square
    # a wall between them: the masks do not touch
    walled = [_room(0, (40, 55), (0, 88), 0.9), _room(1, (40, 55), (91, 180), 0.3)]
    assert len(join_corridor_pieces(Segmentation(grid=GRID, level=0, rooms=walled, method="t")).rooms) == 2
    # touching over less than contact_m (0.5 m of a 1 m rule); with 0.4 m they join
    short = [_room(0, (40, 55), (0, 90), 0.9), _room(1, (50, 55), (90, 180), 0.3)]
    joined = join_corridor_pieces(Segmentation(grid=GRID, level=0, rooms=short, method="t"), contact_m=0.4)
    assert len(joined.rooms) == 1
    assert len(join_corridor_pieces(Segmentation(grid=GRID, level=0, rooms=short, method="t"),
                                    contact_m=1.0, min_elongation=3.0).rooms) == 2


# ---------------------------------------------------------------------- corridors filled in

FILL_GRID = GridSpec(origin_x=0.0, origin_y=0.0, cell=0.05, width=400, height=160)


def _office_floor(*, corridor_piece: float | None = None, shadow: bool = False):
    """A 20 x 8 m floor: a 2 m corridor (rows 60-100) between two rows of 5 m offices, walls at
    floor and ceiling height, every cell scanned. The offices are kept rooms; with
    ``corridor_piece`` the corridor's first 8 m is a kept room of that score; with ``shadow`` a
    1.5 m stretch of the corridor was not scanned."""
    from questmaps.raster.grid import Raster

    h, w = FILL_GRID.shape
    wall = np.zeros((h, w), bool)
    wall[[0, 58, 59, 100, 101, h - 1], :] = True
    wall[:, [0, w - 1]] = True
    for c in range(100, w - 1, 100):
        wall[:58, c - 1:c + 1] = True
        wall[102:, c - 1:c + 1] = True
    density = np.ones((h, w), np.float32)
    if shadow:
        density[60:100, 200:230] = 0
    raster = Raster(density=density, o_ceiling=wall.copy(), o_floor=wall.copy(), grid=FILL_GRID, level=0,
                    floor_z=0.0, ceiling_z=2.6)
    rooms = []
    for c in range(1, w - 1, 100):
        for rows in ((1, 58), (102, h - 1)):
            m = np.zeros((h, w), bool)
            m[rows[0]:rows[1], c + 1:min(c + 98, w - 1)] = True
            rooms.append(RoomInstance(room_id=len(rooms), level=0, mask=m, polygon=None, score=0.95))
    if corridor_piece is not None:
        m = np.zeros((h, w), bool)
        m[60:100, 1:160] = True
        rooms.append(RoomInstance(room_id=len(rooms), level=0, mask=m, polygon=None, score=corridor_piece))
    corridor = np.zeros((h, w), bool)
    corridor[60:100, 1:w - 1] = True
    return raster, Segmentation(grid=FILL_GRID, level=0, rooms=rooms, method="t"), corridor


def _iou(a, b):
    return (a & b).sum() / (a | b).sum()


def test_a_corridor_no_room_claims_is_added():
    from questmaps.segment.corridors import fill_corridors

    raster, seg, corridor = _office_floor(shadow=True)
    out = fill_corridors(seg, raster, score=0.6)
    new = [r for r in out.rooms if r.room_id not in {q.room_id for q in seg.rooms}]
    assert len(new) == 1 and new[0].score == 0.6
    assert _iou(new[0].mask, corridor) > 0.85  # the unscanned shadow counts as corridor floor
    assert all(not (new[0].mask & r.mask).any() for r in seg.rooms)
    assert len(out.rooms) == len(seg.rooms) + 1 and len(seg.rooms) == 8  # the input is unchanged
    # a shadow larger than fill_hole_m2 cuts it in two pieces (each still a corridor)
    cut = fill_corridors(seg, raster, hole_m2=0.5)
    assert len(cut.rooms) == len(seg.rooms) + 2


def test_the_rest_of_a_corridor_joins_the_piece_the_network_kept():
    from questmaps.segment.corridors import fill_corridors

    raster, seg, corridor = _office_floor(corridor_piece=0.7)
    out = fill_corridors(seg, raster)
    assert len(out.rooms) == len(seg.rooms)
    piece = next(r for r in out.rooms if r.room_id == 8)
    assert piece.score == 0.7 and _iou(piece.mask, corridor) > 0.9
    # a faint piece (under room_score) claims nothing: the corridor is added, the piece keeps the rest
    faint = fill_corridors(_office_floor(corridor_piece=0.3)[1], raster)
    added = [r for r in faint.rooms if r.score == 0.6]
    assert len(added) == 1 and _iou(added[0].mask, corridor) > 0.85
    assert not any(r.room_id == 8 for r in faint.rooms) or not (
        next(r for r in faint.rooms if r.room_id == 8).mask & added[0].mask).any()


def test_unclaimed_floor_that_is_no_corridor_is_left_alone():
    from questmaps.segment.corridors import fill_corridors

    raster, seg, _ = _office_floor()
    # too few rooms along it
    assert fill_corridors(seg, raster, min_neighbours=9) is seg
    # an unclaimed office (square, 5 x 2.9 m) is no corridor: only the corridor is added
    seg2 = Segmentation(grid=FILL_GRID, level=0, rooms=seg.rooms[1:], method="t")
    out = fill_corridors(seg2, raster)
    assert len(out.rooms) == len(seg2.rooms) + 1
    # nothing scanned there: nothing added
    dark = dataclasses.replace(raster, density=np.where(_office_floor()[2], 0, raster.density).astype(np.float32))
    assert fill_corridors(seg, dark) is seg


def test_fill_settings_are_checked_and_reach_the_segmenter(tmp_path):
    import pytest

    from questmaps.config import load_config
    from questmaps.errors import InputError

    text = (Path(__file__).resolve().parents[1] / "params.yaml").read_text()
    assert "fill: true" in text
    bad = tmp_path / "params.yaml"
    bad.write_text(text.replace("fill_score: 0.6", "fill_score: 1.5"))
    with pytest.raises(InputError, match="fill_score"):
        load_config(bad)
    bad.write_text(text.replace("fill_min_m2: 8.0", "fill_min_m2: 0"))
    with pytest.raises(InputError, match="fill_min_m2"):
        load_config(bad)
    c = load_config().segmenter.corridors
    assert c.fill and c.fill_min_m2 == 8.0 and c.fill_score == 0.6
