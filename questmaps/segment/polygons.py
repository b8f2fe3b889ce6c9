"""Masks on a raster grid <-> polygons in world metres, overlap resolution, transition linking.

Masks are bool (H, W) arrays on a ``GridSpec`` (row = world +y, col = world +x, see raster.py).
"""

from __future__ import annotations

import cv2
import numpy as np
import shapely
from scipy import ndimage
from shapely.geometry import MultiPolygon, Polygon
from shapely.validation import make_valid

from questmaps.raster.grid import GridSpec


def polygon_to_mask(polygon: Polygon, grid: GridSpec) -> np.ndarray:
    """bool (H, W): cells whose centre lies inside ``polygon`` (world XY metres)."""
    mask = np.zeros(grid.shape, bool)
    if polygon.is_empty:
        return mask
    x0, y0, x1, y1 = polygon.bounds
    c0, r0 = np.floor(grid.world_to_pixel(np.array([x0, y0]))).astype(int)
    c1, r1 = np.ceil(grid.world_to_pixel(np.array([x1, y1]))).astype(int)
    c0, r0 = max(c0, 0), max(r0, 0)
    c1, r1 = min(c1, grid.width), min(r1, grid.height)
    if c1 <= c0 or r1 <= r0:
        return mask
    xs, ys = grid.cell_centers()
    xx, yy = np.meshgrid(xs[c0:c1], ys[r0:r1])
    shapely.prepare(polygon)
    mask[r0:r1, c0:c1] = shapely.contains_xy(polygon, xx, yy)
    return mask


def mask_to_polygon(mask: np.ndarray, grid: GridSpec, *, simplify_m: float | None = None) -> Polygon:
    """The largest connected region of ``mask`` as a simplified polygon in world XY metres.

    Cell edges become polygon edges; holes in the region are kept. ``simplify_m`` defaults to
    half a cell. Returns an empty Polygon for an empty mask.
    """
    if not mask.any():
        return Polygon()
    # Work on the mask's bounding box plus one cell (same labels, same holes: everything outside
    # the box is background connected to the border); outlines are shifted back by whole cells
    # before going to world metres, so the coordinates are exactly those of the full raster.
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    r0, r1 = max(int(rows[0]) - 1, 0), min(int(rows[-1]) + 2, mask.shape[0])
    c0, c1 = max(int(cols[0]) - 1, 0), min(int(cols[-1]) + 2, mask.shape[1])
    mask = mask[r0:r1, c0:c1]
    offset = (c0, r0)
    labels, n = ndimage.label(mask)
    if n > 1:
        sizes = ndimage.sum_labels(mask, labels, index=np.arange(1, n + 1))
        region = labels == (int(np.argmax(sizes)) + 1)
    else:
        region = labels == 1
    filled = ndimage.binary_fill_holes(region)
    poly = _trace_exterior(filled, grid, offset)
    holes = filled & ~region
    if holes.any():
        hole_labels, n_holes = ndimage.label(holes)
        cut = [_trace_exterior(hole_labels == k, grid, offset) for k in range(1, n_holes + 1)]
        poly = poly.difference(shapely.union_all([c for c in cut if not c.is_empty]))
        if isinstance(poly, MultiPolygon):
            poly = max(poly.geoms, key=lambda g: g.area)
    tol = grid.cell * 0.5 if simplify_m is None else simplify_m
    out = poly.simplify(tol, preserve_topology=True) if tol > 0 else poly
    return out if isinstance(out, Polygon) and not out.is_empty else poly


def _trace_exterior(region: np.ndarray, grid: GridSpec, offset: tuple[int, int] = (0, 0)) -> Polygon:
    """Outline of one 4/8-connected region without holes, along cell borders; ``region`` is the
    window of ``grid`` whose cell (0, 0) is grid cell (col, row) = ``offset``."""
    # Upsample x2 so one-cell-wide parts still have an area after tracing; the contour then runs
    # through the centres of the x2 border pixels, a quarter cell inside the true border, so the
    # polygon is grown back by that quarter cell with mitred corners.
    m2 = np.kron(region.astype(np.uint8), np.ones((2, 2), np.uint8))
    contours, _ = cv2.findContours(m2, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    polys = []
    for c in contours:
        if len(c) < 3:
            continue
        cr = (c.reshape(-1, 2).astype(np.float64) + 0.5) / 2.0 + offset
        p = make_valid(Polygon(grid.pixel_to_world(cr)))
        polys.extend(g for g in getattr(p, "geoms", [p]) if isinstance(g, Polygon))
    if not polys:
        return Polygon()
    grown = shapely.union_all(polys).buffer(grid.cell * 0.25, join_style="mitre")
    if isinstance(grown, MultiPolygon):
        grown = max(grown.geoms, key=lambda g: g.area)
    return grown if isinstance(grown, Polygon) else Polygon()


def resolve_overlaps(masks: list[np.ndarray], scores: list[float]) -> list[np.ndarray]:
    """Make masks disjoint: each cell goes to the highest-scoring mask that covers it.

    masks: bool (H, W) each; scores: one per mask. Returns new masks in the same order.
    """
    if not masks:
        return []
    # A cell's owner is the first mask covering it in order of falling (float32) score, ties to the
    # lower index: claimed in that order, each inside its own box.
    order = np.argsort(-np.asarray(scores, np.float32), kind="stable")
    claimed = np.zeros(np.shape(masks[0]), bool)
    out: list[np.ndarray] = [np.zeros(claimed.shape, bool) for _ in masks]
    for k in order:
        m = np.asarray(masks[k], bool)
        window = _box(m)
        if window is None:
            continue
        mine = m[window] & ~claimed[window]
        out[k][window] = mine
        claimed[window] |= mine
    return out


def link_transition(
    transition_mask: np.ndarray, room_masks: list[np.ndarray], room_ids: list[int], *, reach_cells: int = 3
) -> tuple[int | None, int | None]:
    """The two rooms a transition joins: the two with most cells within ``reach_cells`` of it.

    Returns (room_a, room_b) with room_a < room_b, or Nones where fewer rooms touch it.
    """
    if not room_masks:
        return None, None
    # The ring lies within ``reach`` cells of the transition's box: dilated and counted there only.
    reach = max(1, reach_cells)
    window = _box(transition_mask, reach)
    if window is None:
        return None, None
    ring = ndimage.binary_dilation(transition_mask[window], iterations=reach)
    touch = [(int(np.count_nonzero(ring & rm[window])), rid) for rm, rid in zip(room_masks, room_ids)]
    touch = sorted([t for t in touch if t[0] > 0], reverse=True)[:2]
    if not touch:
        return None, None
    if len(touch) == 1:
        return touch[0][1], None
    a, b = sorted([touch[0][1], touch[1][1]])
    return a, b


def _box(mask: np.ndarray, margin: int = 0) -> tuple[slice, slice] | None:
    """The rows and columns of ``mask``'s True cells, grown by ``margin`` (clipped); None if none."""
    rows = np.flatnonzero(mask.any(axis=1))
    if not rows.size:
        return None
    cols = np.flatnonzero(mask[rows[0]:rows[-1] + 1].any(axis=0))
    h, w = mask.shape
    return (slice(max(int(rows[0]) - margin, 0), min(int(rows[-1]) + 1 + margin, h)),
            slice(max(int(cols[0]) - margin, 0), min(int(cols[-1]) + 1 + margin, w)))


def largest_component(mask: np.ndarray) -> np.ndarray:
    """The largest 4-connected component of a bool mask (the mask itself when it has one)."""
    window = _box(mask)
    if window is None:
        return mask
    # Labelled inside the mask's box: the same components, numbered in the same scan order.
    lab, n = ndimage.label(mask[window])
    if n <= 1:
        return mask
    sizes = ndimage.sum(mask[window], lab, index=np.arange(1, n + 1))
    out = np.zeros(mask.shape, bool)
    out[window] = lab == int(np.argmax(sizes)) + 1
    return out
