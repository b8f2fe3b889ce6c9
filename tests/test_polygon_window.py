"""mask_to_polygon traces the mask's bounding-box window: the same polygon, vertex for vertex, as
tracing the whole raster."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scipy import ndimage
from shapely.geometry import MultiPolygon, Polygon

from questmaps.raster.grid import GridSpec
from questmaps.segment.polygons import _trace_exterior, mask_to_polygon


def _full_raster(mask: np.ndarray, grid: GridSpec) -> Polygon:
    """The definition on the whole raster (no window)."""
    labels, n = ndimage.label(mask)
    sizes = ndimage.sum_labels(mask, labels, index=np.arange(1, n + 1))
    region = labels == (int(np.argmax(sizes)) + 1)
    filled = ndimage.binary_fill_holes(region)
    poly = _trace_exterior(filled, grid)
    holes = filled & ~region
    if holes.any():
        hl, nh = ndimage.label(holes)
        poly = poly.difference(shapely.union_all([_trace_exterior(hl == k, grid) for k in range(1, nh + 1)]))
        if isinstance(poly, MultiPolygon):
            poly = max(poly.geoms, key=lambda g: g.area)
    out = poly.simplify(grid.cell * 0.5, preserve_topology=True)
    return out if isinstance(out, Polygon) and not out.is_empty else poly


@pytest.mark.parametrize("seed", range(6))
def test_window_gives_the_full_raster_polygon(seed):
    rng = np.random.default_rng(seed)
    grid = GridSpec(-13.37, 4.21, 0.05, 300, 260)
    mask = np.zeros(grid.shape, bool)
    y, x = rng.integers(0, 220), rng.integers(0, 250)
    mask[y : y + 40, x : x + 50] = rng.random(mask[y : y + 40, x : x + 50].shape) > 0.1
    mask[y + 10 : y + 20, x + 10 : x + 20] = False  # a hole
    if seed % 2:
        mask[:8, :25] = True  # a second piece on the raster's edge
    assert mask_to_polygon(mask, grid).equals_exact(_full_raster(mask, grid), 0)


def test_empty_mask():
    assert mask_to_polygon(np.zeros((5, 5), bool), GridSpec(0.0, 0.0, 0.1, 5, 5)).is_empty
