"""Doorways of lone rooms (questmaps.segment.doorways.link_lone_rooms): a room no doorway joins
keeps the network's best candidate to a neighbour."""

import numpy as np

from questmaps.raster.grid import GridSpec
from questmaps.segment.doorways import GapDoorwaySegmenter, link_lone_rooms
from questmaps.segment.types import RoomInstance, Segmentation, TransitionInstance

GRID = GridSpec(origin_x=0.0, origin_y=0.0, cell=0.1, width=90, height=40)


def _rooms():
    """Three rooms in a row: A | B | C, walls at columns 30 and 60."""
    out = []
    for k, (c0, c1) in enumerate(((0, 29), (31, 59), (61, 90))):
        m = np.zeros(GRID.shape, bool)
        m[:, c0:c1] = True
        out.append(RoomInstance(room_id=k, level=0, mask=m, polygon=None, score=0.9))
    return out


def _door(tid, col, score, rows=(15, 24)):
    m = np.zeros(GRID.shape, bool)
    m[rows[0]:rows[1], col - 2:col + 3] = True
    return TransitionInstance(transition_id=tid, level=0, mask=m, polygon=None, score=score)


def _seg(transitions):
    return Segmentation(grid=GRID, level=0, rooms=_rooms(), transitions=transitions, method="test")


def _kept(seg, threshold=0.5):
    return [(t.transition_id, t.room_a, t.room_b, t.score) for t in seg.transitions if t.score >= threshold]


def test_lone_room_keeps_its_best_candidate():
    # A-B joined confidently; C is lone, with two weak candidates into B
    seg = _seg([_door(0, 30, 0.9), _door(1, 60, 0.25), _door(2, 60, 0.35, rows=(2, 10))])
    out = link_lone_rooms(seg, room_score=0.5, min_score=0.2, score=0.55)
    assert _kept(out) == [(0, None, None, 0.9), (2, 1, 2, 0.55)]
    assert any("lone rooms: 1" in n for n in out.notes)
    assert _kept(seg) == [(0, None, None, 0.9)]  # the input is unchanged


def test_a_candidate_into_a_faint_room_touches_the_lone_room_only():
    # B is a faint detection (a corridor the network could not make out): A's only candidate leads
    # into it, so the doorway is kept on A's side and joins no second kept room
    rooms = _rooms()
    rooms[1] = RoomInstance(room_id=1, level=0, mask=rooms[1].mask, polygon=None, score=0.3)
    weak = _door(0, 30, 0.3)
    weak = TransitionInstance(0, 0, weak.mask, None, 0.3, room_a=0, room_b=1)
    seg = Segmentation(grid=GRID, level=0, rooms=rooms, transitions=[weak, _door(1, 60, 0.9)], method="test")
    out = link_lone_rooms(seg, room_score=0.5, min_score=0.2, score=0.55)
    assert _kept(out) == [(0, 0, None, 0.55), (1, None, None, 0.9)]


def test_joined_rooms_and_weak_candidates_are_left_alone():
    seg = _seg([_door(0, 30, 0.9), _door(1, 60, 0.8), _door(2, 60, 0.3, rows=(2, 10))])
    assert link_lone_rooms(seg) is seg  # every room is joined already
    weak = _seg([_door(0, 30, 0.9), _door(1, 60, 0.1)])
    assert _kept(link_lone_rooms(weak, min_score=0.2)) == [(0, None, None, 0.9)]


def test_wrapper_restores_the_operating_threshold():
    class Inner:
        def segment(self, raster):
            rooms = _rooms() + [RoomInstance(room_id=3, level=0, mask=np.zeros(GRID.shape, bool), polygon=None,
                                             score=0.3)]
            return Segmentation(grid=GRID, level=0, rooms=rooms, method="test",
                                transitions=[_door(0, 30, 0.9), _door(1, 60, 0.3), _door(2, 30, 0.25, rows=(2, 8))])

    class Raster:
        grid = GRID
        density = np.zeros(GRID.shape, np.float32)
        o_floor = np.zeros(GRID.shape, bool)
        o_ceiling = np.zeros(GRID.shape, bool)

    settings = {"enabled": True, "add": False, "confirm": False, "lone_rooms": True, "lone_min_score": 0.2,
                "lone_score": 0.55}
    out = GapDoorwaySegmenter(Inner(), settings, keep_above=0.5).segment(Raster())
    assert [r.room_id for r in out.rooms] == [0, 1, 2]  # the 0.3 room is dropped
    assert [(t.transition_id, t.score) for t in out.transitions] == [(0, 0.9), (1, 0.55)]
