"""Closed doors from the scan's door band: synthetic walls scanned as points."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import box

from questmaps.raster.grid import GridSpec, Raster
from questmaps.raster.scenes import attach_door_band
from questmaps.segment.closed_doors import BAND_M, find_closed_doors
from questmaps.segment.doorways import add_geometric_doorways
from questmaps.segment.types import RoomInstance, Segmentation

CELL = 0.05
W, H = 160, 120  # 8 m x 6 m


def _wall_points(*, half_t=0.07, door=(2.6, 3.5), leaf_half=0.02, angle_deg=0.0, noise=0.004,
                 furniture=None, seed=0):
    """Band points (N, 2) of a 7 m wall along x at y = 3 m (its two faces ``half_t`` off its
    centre line), a closed door's leaf over ``door`` (x range, m) ``leaf_half`` off it, turned by
    ``angle_deg`` about (4, 3); ``furniture``: an x range where a cabinet stands 6 cm in front of
    the lower face (hiding it)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.5, 7.5, 12000)
    side = rng.choice([-1.0, 1.0], len(x))
    off = np.full(len(x), half_t)
    if door is not None:
        off[(x > door[0]) & (x < door[1])] = leaf_half
    if furniture is not None:
        hide = (x > furniture[0]) & (x < furniture[1]) & (side < 0)
        off[hide] = half_t + 0.06
    y = 3.0 + side * off + rng.normal(0, noise, len(x))
    a = np.deg2rad(angle_deg)
    p = np.c_[x - 4.0, y - 3.0] @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
    return (p + [4.0, 3.0]).astype(np.float32)


def _rooms(angle_deg=0.0, gap_m=0.12):
    """Two room masks either side of the wall (as a segmenter draws them: short of it)."""
    grid = GridSpec(0.0, 0.0, CELL, W, H)
    xs, ys = grid.cell_centers()
    X, Y = np.meshgrid(xs, ys)
    a = np.deg2rad(angle_deg)
    v = -(X - 4.0) * np.sin(a) + (Y - 3.0) * np.cos(a)  # offset across the turned wall
    u = (X - 4.0) * np.cos(a) + (Y - 3.0) * np.sin(a)
    along = np.abs(u) < 3.4
    return grid, [along & (v < -gap_m) & (v > -2.5), along & (v > gap_m) & (v < 2.5)]


@pytest.mark.parametrize("angle", [0.0, 23.0])
def test_recessed_stretch_is_a_closed_door_between_the_two_rooms(angle):
    grid, masks = _rooms(angle)
    doors = find_closed_doors(_wall_points(angle_deg=angle), grid, masks, [4, 9])
    assert len(doors) == 1
    d = doors[0]
    assert (d.room_a, d.room_b) == (4, 9)
    assert 0.7 <= d.width_m <= 1.1
    # the mask sits on the door (x 2.6-3.5 before turning), across the wall into both rooms
    rows, cols = np.nonzero(d.mask)
    xy = grid.pixel_to_world(np.c_[cols + 0.5, rows + 0.5])
    a = np.deg2rad(angle)
    u = (xy[:, 0] - 4.0) * np.cos(a) + (xy[:, 1] - 3.0) * np.sin(a) + 4.0
    assert 2.4 <= u.min() and u.max() <= 3.7
    assert (d.mask & masks[0]).any() and (d.mask & masks[1]).any()


def test_plain_wall_and_furniture_in_front_are_no_door():
    grid, masks = _rooms()
    assert find_closed_doors(_wall_points(door=None), grid, masks, [0, 1]) == []
    assert find_closed_doors(_wall_points(door=None, furniture=(2.5, 3.5)), grid, masks, [0, 1]) == []


def test_too_narrow_or_too_wide_a_recess_is_no_door():
    grid, masks = _rooms()
    assert find_closed_doors(_wall_points(door=(3.0, 3.3)), grid, masks, [0, 1]) == []
    assert find_closed_doors(_wall_points(door=(1.0, 4.0)), grid, masks, [0, 1]) == []


def test_no_points_or_one_room():
    grid, masks = _rooms()
    pts = _wall_points()
    assert find_closed_doors(np.zeros((0, 2), np.float32), grid, masks, [0, 1]) == []
    assert find_closed_doors(pts, grid, masks[:1], [0]) == []
    assert find_closed_doors(pts[:5], grid, masks, [0, 1]) == []


def _raster(grid, band):
    z = np.zeros(grid.shape, bool)
    return Raster(density=np.full(grid.shape, 0.01, np.float32), o_ceiling=z, o_floor=z.copy(), grid=grid, level=0,
                  floor_z=0.0, ceiling_z=2.7, band_xy=band)


def _seg(grid, masks):
    rooms = [RoomInstance(room_id=k, level=0, mask=m, polygon=box(0, 0, 1, 1), score=0.9) for k, m in enumerate(masks)]
    return Segmentation(grid=grid, level=0, rooms=rooms, transitions=[])


def test_add_geometric_doorways_adds_the_closed_door_only_with_a_door_band():
    grid, masks = _rooms()
    out = add_geometric_doorways(_seg(grid, masks), _raster(grid, _wall_points()), lone_rooms=False)
    assert len(out.transitions) == 1
    t = out.transitions[0]
    assert {t.room_a, t.room_b} == {0, 1}
    assert any(n.startswith("closed doors from the scan: 1 added") for n in out.notes)
    none = add_geometric_doorways(_seg(grid, masks), _raster(grid, None), lone_rooms=False)
    assert none.transitions == [] and not any("closed doors" in n for n in none.notes)
    off = add_geometric_doorways(_seg(grid, masks), _raster(grid, _wall_points()), lone_rooms=False,
                                 closed_doors=False)
    assert off.transitions == []


def test_attach_door_band_keeps_the_band_heights_in_the_grid_frame():
    grid, _ = _rooms()
    pts = np.array([[1.0, 2.0, 0.1], [1.5, 2.5, 1.0], [2.0, 3.0, 2.5], [2.5, 3.5, 1.7]])
    r = _raster(grid, None)
    r.floor_z = 0.0
    attach_door_band([r], pts)
    assert r.band_xy.dtype == np.float32
    np.testing.assert_allclose(r.band_xy, [[1.5, 2.5], [2.5, 3.5]])
    assert BAND_M[0] < 1.0 < BAND_M[1]
    # a levelled raster: points are turned by its rotation first (here 90 degrees about z)
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    r2 = _raster(grid, None)
    r2.rotation = rot
    attach_door_band([r2], pts)
    np.testing.assert_allclose(r2.band_xy, [[-2.5, 1.5], [-3.5, 2.5]])
    r3 = _raster(grid, None)
    attach_door_band([r3], np.c_[np.zeros((10, 2)), np.full(10, 1.0)], max_points=3)
    assert 1 <= len(r3.band_xy) <= 4
