"""Doorways into corridors (questmaps.segment.doorways.link_corridor_rooms): a room beside a
corridor that no doorway joins to it keeps the network's best candidate between the two."""

import numpy as np

from questmaps.raster.grid import GridSpec
from questmaps.segment.doorways import link_corridor_rooms
from questmaps.segment.types import RoomInstance, Segmentation, TransitionInstance

GRID = GridSpec(origin_x=0.0, origin_y=0.0, cell=0.1, width=120, height=60)


def _rooms():
    """A 12 x 2 m corridor (rows 0-19) and three 4 x 3.9 m offices below it (rows 21-60)."""
    out = []
    m = np.zeros(GRID.shape, bool)
    m[0:20, :] = True
    out.append(RoomInstance(room_id=0, level=0, mask=m, polygon=None, score=0.9))
    for k, (c0, c1) in enumerate(((0, 39), (41, 79), (81, 120))):
        m = np.zeros(GRID.shape, bool)
        m[21:60, c0:c1] = True
        out.append(RoomInstance(room_id=k + 1, level=0, mask=m, polygon=None, score=0.9))
    return out


def _door(tid, col, score, *, row=20, cols=10, vertical=False):
    m = np.zeros(GRID.shape, bool)
    if vertical:  # in the wall between two offices
        m[row:row + cols, col - 2:col + 3] = True
    else:
        m[row - 2:row + 3, col:col + cols] = True
    return TransitionInstance(transition_id=tid, level=0, mask=m, polygon=None, score=score)


def _seg(transitions, rooms=None):
    return Segmentation(grid=GRID, level=0, rooms=rooms or _rooms(), transitions=transitions, method="test")


def _kept(seg, threshold=0.5):
    return [(t.transition_id, t.room_a, t.room_b, t.score) for t in seg.transitions if t.score >= threshold]


def test_each_office_gets_its_door_into_the_corridor():
    # office 1 has a confident door; office 2 two faint candidates (the better one is kept); office 3
    # one between offices 2 and 3 only (no corridor on either side: left alone)
    seg = _seg([_door(0, 10, 0.9), _door(1, 50, 0.25), _door(2, 62, 0.4), _door(3, 80, 0.45, row=35, vertical=True)])
    out = link_corridor_rooms(seg, room_score=0.5, min_score=0.2, score=0.55)
    assert _kept(out) == [(0, None, None, 0.9), (2, 0, 2, 0.55)]
    assert any("doorways into corridors: 1" in n for n in out.notes)
    assert _kept(seg) == [(0, None, None, 0.9)]  # the input is unchanged


def test_what_is_left_alone():
    # every office joined already
    joined = _seg([_door(0, 10, 0.9), _door(1, 50, 0.8), _door(2, 90, 0.7)])
    assert link_corridor_rooms(joined) is joined
    # a candidate under min_score, and one that overlaps a kept doorway
    weak = _seg([_door(0, 10, 0.9), _door(1, 50, 0.1), _door(2, 12, 0.3)])
    assert _kept(link_corridor_rooms(weak, min_score=0.2)) == [(0, None, None, 0.9)]
    # no corridor: four square rooms
    rooms = _rooms()
    square = np.zeros(GRID.shape, bool)
    square[0:20, 0:20] = True
    rooms[0] = RoomInstance(room_id=0, level=0, mask=square, polygon=None, score=0.9)
    no_corridor = _seg([_door(1, 5, 0.3, cols=10)], rooms=rooms)
    assert link_corridor_rooms(no_corridor) is no_corridor
    # the corridor is a faint detection: not a kept room, so nothing is joined to it
    rooms = _rooms()
    rooms[0] = RoomInstance(room_id=0, level=0, mask=rooms[0].mask, polygon=None, score=0.3)
    faint = _seg([_door(1, 50, 0.3)], rooms=rooms)
    assert link_corridor_rooms(faint) is faint


def test_a_short_corridor_is_left_alone():
    # the corridor's centre line is 12 m (a 12 x 2 m strip): a hallway under min_length_m is no corridor
    seg = _seg([_door(0, 10, 0.9), _door(1, 50, 0.3)])
    assert link_corridor_rooms(seg, min_length_m=15.0) is seg
    assert _kept(link_corridor_rooms(seg, min_length_m=10.0)) == [(0, None, None, 0.9), (1, 0, 2, 0.55)]
    # a ring of corridor around a courtyard: its centre line is the loop, not the box's side
    rooms = _rooms()
    ring = np.zeros(GRID.shape, bool)
    ring[0:20, :] = True
    ring[4:16, 4:116] = False  # the 12 x 2 m box, 0.4 m wide all round: about 19 m of loop
    rooms[0] = RoomInstance(room_id=0, level=0, mask=ring, polygon=None, score=0.9)
    loop = _seg([_door(1, 50, 0.3)], rooms=rooms)
    assert _kept(link_corridor_rooms(loop, min_length_m=15.0)) == [(1, 0, 2, 0.55)]


def test_the_step_is_on_by_default_and_named():
    from questmaps.config import load_config
    from questmaps.segment.doorways import GapDoorwaySegmenter

    settings = load_config().segmenter.doorways
    assert settings.corridor_rooms is True and settings.corridor_min_length_m > 0

    class Inner:
        name = "net"

    on = GapDoorwaySegmenter(Inner(), {"lone_rooms": True, "corridor_rooms": True})
    assert on.describe_parts()[-2:] == ["doorways of lone rooms", "doorways into corridors"]
    assert "doorways into corridors" not in GapDoorwaySegmenter(Inner(), {"lone_rooms": True}).describe_parts()
