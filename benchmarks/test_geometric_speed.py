"""Speed of the training-free segmenter on one level of a 12-room house (run: pytest benchmarks/).

The raster is drawn directly (walls as occupied faces in both slices, doorways free in the floor
slice with a lintel in the ceiling slice, stray points), 18 m x 12 m at the default 0.05 m cell.
"""

import numpy as np
import pytest
from scipy import ndimage
from shapely.geometry import box
from shapely.ops import unary_union

from questmaps.raster.grid import Raster, fit_grid
from questmaps.segment.geometric.segmenter import geometric_segment
from questmaps.segment.polygons import polygon_to_mask

WALL = 0.15


def _grid_house(*, cols: int = 4, rows: int = 3, w: float = 4.5, h: float = 4.0, cell: float = 0.05) -> Raster:
    rng = np.random.default_rng(0)
    rooms, doors = [], []
    for i in range(rows):
        for j in range(cols):
            x0, y0 = j * (w + WALL), i * (h + WALL)
            rooms.append(box(x0, y0, x0 + w, y0 + h))
            if j + 1 < cols:  # door to the right neighbour
                doors.append(box(x0 + w, y0 + 1.0, x0 + w + WALL, y0 + 1.9))
            if i + 1 < rows:  # door to the room above
                doors.append(box(x0 + 1.5, y0 + h, x0 + 2.4, y0 + h + WALL))
    inner = unary_union(rooms)
    outline = inner.buffer(WALL, join_style="mitre")
    x0, y0, x1, y1 = outline.bounds
    grid = fit_grid(np.array([[x0, y0], [x1, y1]]), cell=cell, padding_m=0.5)
    door = np.any([polygon_to_mask(d, grid) for d in doors], axis=0)
    free = polygon_to_mask(inner, grid) | door
    solid = polygon_to_mask(outline, grid) & ~free
    eight = np.ones((3, 3), bool)

    def faces(a, b):  # the cell rows either side of a surface between a and b
        return (a & ndimage.binary_dilation(b, eight)) | (b & ndimage.binary_dilation(a, eight))

    o_floor = faces(solid, free)
    o_ceiling = faces(solid | door, free & ~door)
    density = np.where(free, rng.uniform(0.1, 0.4, grid.shape), 0.0).astype(np.float32)
    density[o_floor | o_ceiling] = 1.0
    stray = rng.random(grid.shape) < 0.01
    density[stray] = np.maximum(density[stray], 0.02)
    return Raster(density, o_ceiling | (stray & (rng.random(grid.shape) < 0.2)), o_floor, grid, 0, 0.0, 2.6)


@pytest.fixture(scope="module")
def house() -> Raster:
    return _grid_house()


def test_geometric_segment_speed(benchmark, house):
    seg = benchmark(geometric_segment, house)
    assert len(seg.rooms) == 12
    assert len(seg.transitions) == 17
