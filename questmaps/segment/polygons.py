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

from questmaps.raster import GridSpec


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

    Cell edges become polygon edges (``simplify_m`` defaults to half a cell). Returns an empty
    Polygon for an empty mask.
    """
    if not mask.any():
        return Polygon()
    m = np.ascontiguousarray(mask.astype(np.uint8))
    # Upsample x2 so contours trace cell borders rather than cell centres.
    m2 = np.kron(m, np.ones((2, 2), np.uint8))
    contours, hierarchy = cv2.findContours(m2, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return Polygon()
    hierarchy = hierarchy[0]
    polys: list[Polygon] = []
    for i, c in enumerate(contours):
        if hierarchy[i][3] != -1 or len(c) < 3:
            continue  # holes are collected with their parent below
        holes = [
            _from_cv(contours[j], grid)
            for j in range(len(contours))
            if hierarchy[j][3] == i and len(contours[j]) >= 3
        ]
        p = Polygon(_from_cv(c, grid), holes)
        if not p.is_valid:
            p = make_valid(p)
            if isinstance(p, MultiPolygon):
                p = max(p.geoms, key=lambda g: g.area)
            elif not isinstance(p, Polygon):
                polys_in = [g for g in getattr(p, "geoms", []) if isinstance(g, Polygon)]
                if not polys_in:
                    continue
                p = max(polys_in, key=lambda g: g.area)
        polys.append(p)
    if not polys:
        return Polygon()
    # Contours run through the centres of the border cells of the x2 mask, a quarter cell inside
    # the true cell border: grow back by that quarter cell with mitred corners.
    best = max(polys, key=lambda g: g.area).buffer(grid.cell * 0.25, join_style="mitre")
    if not isinstance(best, Polygon):
        best = max(best.geoms, key=lambda g: g.area)
    tol = grid.cell * 0.5 if simplify_m is None else simplify_m
    out = best.simplify(tol, preserve_topology=True) if tol > 0 else best
    return out if isinstance(out, Polygon) else best


def _from_cv(contour: np.ndarray, grid: GridSpec) -> np.ndarray:
    # Contour points on the x2 grid are pixel centres of the upsampled mask; (p + 0.5) / 2 maps
    # them to continuous pixel coordinates of the original grid.
    cr = (contour.reshape(-1, 2).astype(np.float64) + 0.5) / 2.0
    return grid.pixel_to_world(cr)


def resolve_overlaps(masks: list[np.ndarray], scores: list[float]) -> list[np.ndarray]:
    """Make masks disjoint: each cell goes to the highest-scoring mask that covers it.

    masks: bool (H, W) each; scores: one per mask. Returns new masks in the same order.
    """
    if not masks:
        return []
    stack = np.stack(masks).astype(bool)
    weight = np.where(stack, np.asarray(scores, np.float32)[:, None, None], -1.0)
    owner = weight.argmax(0)
    covered = stack.any(0)
    return [(owner == k) & covered for k in range(len(masks))]


def link_transition(
    transition_mask: np.ndarray, room_masks: list[np.ndarray], room_ids: list[int], *, reach_cells: int = 3
) -> tuple[int | None, int | None]:
    """The two rooms a transition joins: the two with most cells within ``reach_cells`` of it.

    Returns (room_a, room_b) with room_a < room_b, or Nones where fewer rooms touch it.
    """
    if not room_masks:
        return None, None
    ring = ndimage.binary_dilation(transition_mask, iterations=max(1, reach_cells))
    touch = [(int((ring & rm).sum()), rid) for rm, rid in zip(room_masks, room_ids)]
    touch = sorted([t for t in touch if t[0] > 0], reverse=True)[:2]
    if not touch:
        return None, None
    if len(touch) == 1:
        return touch[0][1], None
    a, b = sorted([touch[0][1], touch[1][1]])
    return a, b
