"""Raster-channel operations of the geometric segmenter: lengths in metres to cells, straight-run
filtering of the slice occupancy, the scanned-area mask, morphology helpers.

Masks are bool (H, W) on a raster grid (row = world +y, col = world +x).
"""

from __future__ import annotations

import cv2
import numpy as np

CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


def window(mask: np.ndarray, margin: int) -> tuple[slice, slice]:
    """The bounding box of ``mask`` grown by ``margin`` cells, clipped to the array."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    h, w = mask.shape
    return (
        slice(max(rows[0] - margin, 0), min(rows[-1] + margin + 1, h)),
        slice(max(cols[0] - margin, 0), min(cols[-1] + margin + 1, w)),
    )


def cells(metres: float, cell: float, *, minimum: int = 1) -> int:
    """A length in metres as a whole number of cells of size ``cell`` (m), at least ``minimum``."""
    return max(minimum, round(metres / cell))


def disk(radius_cells: int) -> np.ndarray:
    """uint8 (2r+1, 2r+1) elliptical structuring element."""
    d = 2 * radius_cells + 1
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d, d))


def _line_kernels(length_cells: int, n_angles: int = 12) -> list[np.ndarray]:
    """float32 line kernels (one cell wide, ``length_cells`` long, summing to 1) at n angles."""
    size = length_cells | 1
    half = size // 2
    out = []
    for k in range(n_angles):
        a = np.pi * k / n_angles
        img = np.zeros((size, size), np.uint8)
        dx, dy = half * np.cos(a), half * np.sin(a)
        p0 = (round(half - dx), round(half - dy))
        p1 = (round(half + dx), round(half + dy))
        cv2.line(img, p0, p1, 1, 1)
        out.append(img.astype(np.float32) / img.sum())
    return out


def on_lines(occ: np.ndarray, *, length_cells: int, fill: float) -> np.ndarray:
    """Occupied cells on a straight run of occupied cells at least ``length_cells`` long.

    A cell is kept when, in some direction, a segment of that length through a cell next to it is at
    least ``fill`` occupied. Walls and lintels are long runs; stray points (dense near the
    scanner, where range outliers gather) rarely line up, whatever their number.
    """
    f = occ.astype(np.float32)
    best = np.zeros(occ.shape, np.float32)
    for k in _line_kernels(length_cells):
        np.maximum(best, cv2.filter2D(f, -1, k, borderType=cv2.BORDER_CONSTANT), out=best)
    on = best >= fill
    return occ & cv2.dilate(on.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)


def observed_mask(density: np.ndarray, *, window_cells: int) -> np.ndarray:
    """bool (H, W): cells whose surrounding window holds clearly more points than stray outliers.

    Point counts are recovered from the normalised density (its smallest non-zero value is one
    point) and summed over ``window_cells`` squares: far from every scanner the floor is too sparse
    to fill each cell, but not each window. The threshold adapts to the scan (floor densities differ
    several-fold between scans): half of Otsu's threshold between empty and scanned windows on
    log counts.
    """
    counts = (density / density[density > 0].min()).astype(np.float32)
    sums = cv2.boxFilter(counts, -1, (window_cells, window_cells), normalize=False)
    logs = np.log1p(sums)
    top = float(logs.max())
    if top <= 0:
        return sums > 0
    otsu, _ = cv2.threshold(np.round(logs / top * 255).astype(np.uint8), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    dense = sums >= 0.5 * np.expm1(otsu / 255.0 * top)
    # Only cells that hold points, so the window does not bleed past the outer walls; a small
    # closing fills the sparse floor between them.
    return close(dense & (density > 0), max(1, window_cells // 4))


def close(mask: np.ndarray, radius_cells: int) -> np.ndarray:
    """Morphological closing of a bool mask with a disk of ``radius_cells``."""
    # cv2's default border value leaves the image border out of dilation/erosion.
    return cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, disk(radius_cells)) > 0
