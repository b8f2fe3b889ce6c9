"""Object -> room: point-in-polygon first, nearest room cell (KD-tree) as the fallback."""

import numpy as np
import pytest
from shapely.geometry import box

from questmaps.errors import InputError
from questmaps.objects.assign import NO_ROOM, assign_objects, object_levels
from questmaps.raster.grid import GridSpec
from questmaps.scene import Level
from questmaps.segment.polygons import polygon_to_mask
from questmaps.segment.types import RoomInstance, Segmentation

GRID = GridSpec(-1.0, -1.0, 0.1, 100, 60)  # x in [-1, 9), y in [-1, 5)


def _seg(rooms: dict[int, tuple], level: int = 0) -> Segmentation:
    inst = []
    for rid, b in rooms.items():
        poly = box(*b)
        inst.append(RoomInstance(rid, level, polygon_to_mask(poly, GRID), poly, 0.9))
    return Segmentation(grid=GRID, level=level, rooms=inst)


TWO = {0: (0, 0, 4, 3), 1: (4.2, 0, 7, 3)}  # a 0.2 m wall gap between the rooms


def test_inside_objects_go_to_their_room():
    a = assign_objects(
        np.array([[1, 1, 0.5], [5, 2, 1.0], [3.9, 2.9, 0.1]]), segmentations=[_seg(TWO)]
    )
    assert a.room_id.tolist() == [0, 1, 0]
    assert a.inside.all() and (a.distance_m == 0).all()


def test_object_in_the_wall_goes_to_the_nearest_room_cell():
    # x = 4.13 lies in the gap, nearer room 1 (starts at 4.2) than room 0 (ends at 4.0).
    a = assign_objects(np.array([[4.13, 1.5, 0.5], [4.05, 1.5, 0.5]]), segmentations=[_seg(TWO)])
    assert a.room_id.tolist() == [1, 0]
    assert not a.inside.any()
    assert (a.distance_m > 0).all() and (a.distance_m < 0.2).all()


def test_far_objects_respect_max_distance():
    far = np.array([[20.0, 20.0, 0.5]])
    assert assign_objects(far, segmentations=[_seg(TWO)]).room_id.tolist() == [
        1
    ]  # paper: always nearest
    a = assign_objects(far, segmentations=[_seg(TWO)], max_distance_m=1.0)
    assert a.room_id.tolist() == [NO_ROOM] and np.isinf(a.distance_m[0])


def test_levels_keep_objects_on_their_storey():
    # the same XY footprint on both storeys; z decides
    segs = [_seg({0: (0, 0, 4, 3)}, level=0), _seg({1: (0, 0, 4, 3)}, level=1)]
    levels = [Level(0, 0.0, 2.6), Level(1, 3.0, 5.6)]
    a = assign_objects(
        np.array([[1, 1, 0.8], [1, 1, 3.5], [1, 1, 2.85]]), segmentations=segs, levels=levels
    )
    assert a.room_id.tolist() == [0, 1, 1]  # 2.85 is within 0.3 m below the upper floor
    assert a.level.tolist() == [0, 1, 1]
    assert object_levels(np.array([[0, 0, -5.0]]), levels).tolist() == [0]


def test_empty_and_roomless_cases():
    a = assign_objects(np.zeros((0, 3)), segmentations=[_seg(TWO)])
    assert a.room_id.shape == (0,) and a.level.shape == (0,)
    b = assign_objects(np.array([[1, 1, 1.0]]), segmentations=[Segmentation(grid=GRID, level=0)])
    assert b.room_id.tolist() == [NO_ROOM]
    c = assign_objects(np.array([[1, 1, 1.0]]), segmentations=[])
    assert c.room_id.tolist() == [NO_ROOM]


def test_malformed_centroids_are_refused():
    with pytest.raises(InputError, match=r"\(n, 3\)"):
        assign_objects(np.zeros((4, 2)), segmentations=[_seg(TWO)])
    with pytest.raises(InputError, match="NaN"):
        assign_objects(np.array([[np.nan, 0, 0]]), segmentations=[_seg(TWO)])
