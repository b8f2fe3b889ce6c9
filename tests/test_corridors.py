"""Corridor pieces joined into one room (questmaps.segment.corridors)."""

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
