"""Splitting free space at narrow necks: a distance-transform watershed with basins merged by
their saddles, and the footprint of an opening between two split regions.

Masks are bool (H, W) on a raster grid; distances in metres.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from questmaps.errors import InputError
from questmaps.segment.geometric.channels import CROSS, disk, window

_FOUR = ndimage.generate_binary_structure(2, 1)
_EIGHT = ndimage.generate_binary_structure(2, 2)


def _flood_basins(domain: np.ndarray, dt: np.ndarray, *, step: float) -> tuple[np.ndarray, int]:
    """Watershed basins of the distance transform, flooded from its maxima downwards.

    dt is quantised in ``step`` levels; at each level, labelled basins grow (4-connected) over the
    newly reached free cells, and reached cells no basin touches start a new basin (a maximum).
    Returns int32 (H, W) basin labels (0 outside ``domain``) and the number of basins.
    """
    q = np.where(domain, np.floor(dt / step), -1).astype(np.int64)
    basins = np.zeros(domain.shape, np.uint16)
    n = 0
    for level in range(int(q.max()), -1, -1):
        active = q >= level
        while True:
            grown = cv2.dilate(basins, CROSS).astype(np.int32)
            reach = active & (basins == 0) & (grown > 0)
            if not reach.any():
                break
            basins[reach] = grown[reach]
        fresh = active & (basins == 0)
        if fresh.any():
            lab, k = ndimage.label(fresh, structure=_FOUR)
            if n + k >= np.iinfo(np.uint16).max:
                raise InputError("free space splits into too many basins (is the raster noise?)")
            basins[fresh] = lab[fresh] + n
            n += k
    return basins.astype(np.int32), n


def split_at_necks(
    domain: np.ndarray,
    *,
    cell: float,
    neck_ratio: float,
    max_opening_m: float,
    min_room_area_m2: float,
) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Watershed of the distance transform with basins merged unless a narrow neck parts them.

    domain: bool (H, W) free space. Returns int32 (H, W) labels (0 outside, 1..n rooms) and the
    pairs of final labels that were split at a neck (candidates for lintel-less transitions).
    """
    if not domain.any():
        return np.zeros(domain.shape, np.int32), []
    dt = cv2.distanceTransform(domain.astype(np.uint8), cv2.DIST_L2, 5).astype(np.float64) * cell
    basins, n_markers = _flood_basins(domain, dt, step=0.5 * cell)
    labels_idx = np.arange(n_markers + 1)
    peak = np.zeros(n_markers + 1)
    peak[1:] = ndimage.maximum(dt, basins, labels_idx[1:])
    area = np.bincount(basins.ravel(), minlength=n_markers + 1).astype(np.float64) * cell * cell

    # Saddle between two basins: the widest point of their shared border.
    pairs, values = [], []
    for a, b, da, db in (
        (basins[:, :-1], basins[:, 1:], dt[:, :-1], dt[:, 1:]),
        (basins[:-1, :], basins[1:, :], dt[:-1, :], dt[1:, :]),
    ):
        sel = (a != b) & (a > 0) & (b > 0)
        lo, hi = np.minimum(a[sel], b[sel]), np.maximum(a[sel], b[sel])
        pairs.append(lo.astype(np.int64) * (n_markers + 1) + hi)
        values.append(np.minimum(da[sel], db[sel]))
    key = np.concatenate(pairs)
    val = np.concatenate(values)
    uniq, inv = np.unique(key, return_inverse=True)
    saddle = np.zeros(len(uniq))
    np.maximum.at(saddle, inv, val)

    parent = labels_idx.copy()

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    kept: list[tuple[int, int]] = []
    for k in np.argsort(-saddle, kind="stable"):
        a, b = find(int(uniq[k] // (n_markers + 1))), find(int(uniq[k] % (n_markers + 1)))
        if a == b:
            continue
        s = saddle[k]
        narrow = s < neck_ratio * min(peak[a], peak[b]) and 2.0 * s <= max_opening_m
        if narrow and min(area[a], area[b]) >= min_room_area_m2:
            kept.append((a, b))
            continue
        parent[b] = a
        peak[a] = max(peak[a], peak[b])
        area[a] += area[b]
    roots = np.array([find(i) for i in labels_idx])
    roots[0] = 0
    _, dense = np.unique(roots, return_inverse=True)
    merged = dense[basins].astype(np.int32)
    split = sorted({tuple(sorted((int(dense[find(a)]), int(dense[find(b)])))) for a, b in kept})
    return merged, [s for s in split if s[0] != s[1]]


def neck_opening(
    room_a: np.ndarray, room_b: np.ndarray, barrier: np.ndarray, *, reach_cells: int, max_len_cells: float
) -> np.ndarray | None:
    """The footprint of the opening between two regions split at a neck, or None if it is none.

    An opening is a short border (at most ``max_len_cells`` long) flanked by two separate wall
    ends (jambs) within ``reach_cells``; a border in open space or along a whole wall is not one.
    The footprint is the free part of the convex hull of the border and the nearby wall ends: it
    spans the opening's width and the wall's thickness.
    """
    border = (cv2.dilate(room_a.astype(np.uint8), CROSS).astype(bool) & room_b) | (
        cv2.dilate(room_b.astype(np.uint8), CROSS).astype(bool) & room_a
    )
    if not border.any():
        return None
    win = window(border, 2 * reach_cells + 2)
    b, bar = border[win], barrier[win]
    rows, cols = np.nonzero(b)
    (_, _), (w, h), _ = cv2.minAreaRect(np.stack([cols, rows], 1).astype(np.float32))
    if max(w, h) + 1 > max_len_cells:
        return None
    near = cv2.dilate(b.astype(np.uint8), disk(reach_cells)).astype(bool)
    ends = near & bar
    if ndimage.label(ends, structure=_EIGHT)[1] < 2:
        return None
    rows, cols = np.nonzero(ends | b)
    hull = cv2.convexHull(np.stack([cols, rows], 1).astype(np.int32))
    fill = np.zeros(b.shape, np.uint8)
    cv2.fillConvexPoly(fill, hull, 1)
    out = np.zeros(barrier.shape, bool)
    out[win] = (fill > 0) & near & ~bar & (room_a[win] | room_b[win])
    return out if out.any() else None
