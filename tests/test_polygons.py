import numpy as np
import pytest
from shapely.geometry import Point, Polygon, box

from questmaps.raster.grid import GridSpec
from questmaps.segment.polygons import (
    link_transition,
    mask_to_polygon,
    polygon_to_mask,
    resolve_overlaps,
)

GRID = GridSpec(origin_x=-1.0, origin_y=2.0, cell=0.1, width=60, height=50)


def test_box_round_trips_exactly_on_cell_borders():
    p = box(0.0, 3.0, 2.0, 4.5)
    m = polygon_to_mask(p, GRID)
    assert m.sum() == pytest.approx(p.area / GRID.cell**2)
    q = mask_to_polygon(m, GRID)
    assert q.symmetric_difference(p).area < 1e-9
    assert np.array_equal(polygon_to_mask(q, GRID), m)


@pytest.mark.parametrize("shape", [Point(1.5, 4.0).buffer(1.2), Polygon([(0, 3), (3, 3), (0, 6)])])
def test_curved_and_angled_shapes_round_trip_to_same_cells(shape):
    m = polygon_to_mask(shape, GRID)
    q = mask_to_polygon(m, GRID, simplify_m=0.0)
    assert np.array_equal(polygon_to_mask(q, GRID), m)
    assert abs(q.area - shape.area) < 0.1 * shape.area


def test_polygon_with_hole_keeps_hole():
    outer = box(0, 3, 3, 6)
    donut = outer.difference(box(1, 4, 2, 5))
    q = mask_to_polygon(polygon_to_mask(donut, GRID), GRID)
    assert len(q.interiors) == 1
    assert q.area == pytest.approx(donut.area, rel=1e-6)


def test_empty_inputs():
    assert polygon_to_mask(Polygon(), GRID).sum() == 0
    assert mask_to_polygon(np.zeros(GRID.shape, bool), GRID).is_empty
    outside = box(100, 100, 101, 101)
    assert polygon_to_mask(outside, GRID).sum() == 0
    assert resolve_overlaps([], []) == []


def test_resolve_overlaps_gives_each_cell_to_best_score():
    a = polygon_to_mask(box(0, 3, 2, 5), GRID)
    b = polygon_to_mask(box(1, 3, 3, 5), GRID)
    ra, rb = resolve_overlaps([a, b], [0.6, 0.9])
    assert not (ra & rb).any()
    assert (ra | rb).sum() == (a | b).sum()
    assert rb.sum() == b.sum()  # the higher score keeps all its cells


def test_link_transition_finds_the_two_rooms_either_side():
    left = polygon_to_mask(box(0, 3, 1.9, 5), GRID)
    right = polygon_to_mask(box(2.1, 3, 4, 5), GRID)
    far = polygon_to_mask(box(0, 5.5, 1, 6.5), GRID)
    door = polygon_to_mask(box(1.9, 3.8, 2.1, 4.6), GRID)
    assert link_transition(door, [right, far, left], [7, 3, 5]) == (5, 7)
    assert link_transition(door, [far], [3]) == (None, None)
    assert link_transition(door, [left], [5]) == (5, None)
