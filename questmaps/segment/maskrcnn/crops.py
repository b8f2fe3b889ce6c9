"""Mask probabilities kept as the windows that hold them, not as full rasters.

A detection's mask probability map is zero outside its box, and on a large level the box is a
small part of the raster: a doorway's is a few dozen cells of a raster of a quarter of a million.
:class:`CroppedProbs` holds N maps on one (H, W) grid as an origin and a window each, so that
pasting, turning back, voting and de-duplicating read and write those windows only, and a full
raster is made only for the masks a segmentation keeps. It reads like the float32 (N, H, W) array
it stands for where that is all a caller needs: ``len``, ``shape``, ``probs[i]`` (a full (H, W)
map), ``probs[index array]`` (a subset) and ``np.asarray(probs)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class CroppedProbs:
    """N float32 probability maps on an (H, W) grid, map i being ``values[i]`` at ``origins[i]``
    (row, column of its first cell) and zero elsewhere."""

    __slots__ = ("grid_shape", "origins", "values")

    def __init__(self, grid_shape: tuple[int, int], origins: Sequence | np.ndarray,
                 values: Sequence[np.ndarray]) -> None:
        self.grid_shape = (int(grid_shape[0]), int(grid_shape[1]))
        self.origins = np.asarray(origins, np.int64).reshape(-1, 2)
        self.values = [np.asarray(v, np.float32) for v in values]
        if len(self.values) != len(self.origins):
            raise ValueError(f"{len(self.origins)} origins for {len(self.values)} windows")

    # -- the array it stands for ----------------------------------------------------------------
    @classmethod
    def empty(cls, grid_shape: tuple[int, int]) -> CroppedProbs:
        return cls(grid_shape, np.zeros((0, 2), np.int64), [])

    @classmethod
    def from_dense(cls, probs: np.ndarray) -> CroppedProbs:
        """The windows of a float (N, H, W) array: each map's box of non-zero cells."""
        probs = np.asarray(probs, np.float32)
        origins, values = [], []
        for p in probs:
            rows = np.flatnonzero(p.any(axis=1))
            if not rows.size:
                origins.append((0, 0))
                values.append(np.zeros((0, 0), np.float32))
                continue
            cols = np.flatnonzero(p[rows[0]:rows[-1] + 1].any(axis=0))
            r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
            origins.append((r0, c0))
            values.append(np.ascontiguousarray(p[r0:r1, c0:c1]))
        return cls(probs.shape[1:], origins, values)

    @property
    def shape(self) -> tuple[int, int, int]:
        return (len(self.values), *self.grid_shape)

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(np.float32)

    def __len__(self) -> int:
        return len(self.values)

    def window(self, i: int) -> tuple[int, int, int, int]:
        """(r0, r1, c0, c1) of map ``i``'s window on the grid (clipped to it)."""
        r0, c0 = (int(v) for v in self.origins[i])
        h, w = self.values[i].shape
        return r0, r0 + h, c0, c0 + w

    def dense(self, i: int) -> np.ndarray:
        """Map ``i`` as a full float32 (H, W) raster."""
        out = np.zeros(self.grid_shape, np.float32)
        r0, r1, c0, c1 = self.window(i)
        out[r0:r1, c0:c1] = self.values[i]
        return out

    def above(self, i: int, thr: float) -> np.ndarray:
        """Map ``i``'s cells above ``thr`` as a full bool (H, W) mask."""
        out = np.zeros(self.grid_shape, bool)
        r0, r1, c0, c1 = self.window(i)
        out[r0:r1, c0:c1] = self.values[i] > thr
        return out

    def __getitem__(self, key):
        if isinstance(key, (int, np.integer)):
            i = int(key)
            return self.dense(i + len(self) if i < 0 else i)
        idx = np.arange(len(self))[key]
        return CroppedProbs(self.grid_shape, self.origins[idx], [self.values[int(k)] for k in idx])

    def __array__(self, dtype=None, copy=None):
        out = np.zeros(self.shape, np.float32)
        for i in range(len(self)):
            r0, r1, c0, c1 = self.window(i)
            out[i, r0:r1, c0:c1] = self.values[i]
        return out if dtype is None else out.astype(dtype)

    @staticmethod
    def concatenate(parts: Sequence, grid_shape: tuple[int, int]) -> CroppedProbs:
        """One set of the maps of ``parts`` (CroppedProbs or float (N, H, W) arrays), in order."""
        parts = [as_cropped(p) for p in parts]
        origins = [p.origins for p in parts] or [np.zeros((0, 2), np.int64)]
        return CroppedProbs(grid_shape, np.concatenate(origins), [v for p in parts for v in p.values])


def as_cropped(probs) -> CroppedProbs:
    """``probs`` as :class:`CroppedProbs` (a float (N, H, W) array is cut to its maps' boxes)."""
    return probs if isinstance(probs, CroppedProbs) else CroppedProbs.from_dense(probs)


def mask_boxes(probs, thr: float) -> np.ndarray:
    """float32 (N, 4) x1 y1 x2 y2 (cells) of each probability map's cells above ``thr`` (zeros if none)."""
    out = np.zeros((len(probs), 4), np.float32)
    if isinstance(probs, CroppedProbs):
        for i, v in enumerate(probs.values):
            rows, cols = np.nonzero(v > thr)
            if rows.size:
                r0, c0 = probs.origins[i]
                out[i] = (c0 + cols.min(), r0 + rows.min(), c0 + cols.max() + 1, r0 + rows.max() + 1)
        return out
    for i, p in enumerate(probs):
        rows, cols = np.nonzero(p > thr)
        if rows.size:
            out[i] = (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1)
    return out


def binary_windows(probs: CroppedProbs, thr: float) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Each map's cells above ``thr``: (bool window per map cut to those cells, int64 (N, 4) tight
    boxes r0 r1 c0 c1 on the grid, int64 (N,) cell counts); an empty map has a zero box and count."""
    return tight_windows(probs.origins, probs.values, thr)


def tight_windows(origins, values: list[np.ndarray], thr: float) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """:func:`binary_windows` of windows ``values`` at ``origins`` (row, column each)."""
    n = len(values)
    wins: list[np.ndarray] = [np.zeros((0, 0), bool)] * n
    box = np.zeros((n, 4), np.int64)
    area = np.zeros(n, np.int64)
    origins = np.asarray(origins, np.int64).reshape(-1, 2)
    for i, v in enumerate(values):
        m = v > thr
        rows = np.flatnonzero(m.any(axis=1))
        if not rows.size:
            continue
        cols = np.flatnonzero(m.any(axis=0))
        a0, a1, b0, b1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
        wins[i] = m[a0:a1, b0:b1]
        r0, c0 = (int(x) for x in origins[i])
        box[i] = (r0 + a0, r0 + a1, c0 + b0, c0 + b1)
        area[i] = int(np.count_nonzero(wins[i]))
    return wins, box, area


def pair_iou(wins: list[np.ndarray], box: np.ndarray, area: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """float64 (n, n) mask IoU between the maps ``idx`` (of :func:`binary_windows`' output): the
    same values as the IoU of the full masks (0 for an empty mask or boxes that do not overlap)."""
    n = len(idx)
    out = np.zeros((n, n), np.float64)
    if not n:
        return out
    idx = np.asarray(idx, np.int64)
    bx, ar = box[idx], area[idx]
    # only pairs of non-empty masks whose boxes overlap can have cells in common
    y0, y1 = np.maximum(bx[:, None, 0], bx[None, :, 0]), np.minimum(bx[:, None, 1], bx[None, :, 1])
    x0, x1 = np.maximum(bx[:, None, 2], bx[None, :, 2]), np.minimum(bx[:, None, 3], bx[None, :, 3])
    live = (y1 > y0) & (x1 > x0) & (ar[:, None] > 0) & (ar[None, :] > 0)
    for a, b in zip(*np.nonzero(np.triu(live, 1))):
        i, j = int(idx[a]), int(idx[b])
        ya, yb, xa, xb = int(y0[a, b]), int(y1[a, b]), int(x0[a, b]), int(x1[a, b])
        inter = np.count_nonzero(wins[i][ya - box[i, 0]:yb - box[i, 0], xa - box[i, 2]:xb - box[i, 2]]
                                 & wins[j][ya - box[j, 0]:yb - box[j, 0], xa - box[j, 2]:xb - box[j, 2]])
        out[a, b] = out[b, a] = inter / (int(area[i]) + int(area[j]) - inter)
    out[np.arange(n), np.arange(n)] = (ar > 0).astype(np.float64)
    return out


def dihedral_box(box: tuple[int, int, int, int], shape: tuple[int, int], k: int,
                 mirror_first: bool) -> tuple[tuple[int, int, int, int], tuple[int, int]]:
    """Where window (r0, r1, c0, c1) of an (H, W) grid lands when the grid is mirrored left-right
    (when ``mirror_first``) and then turned by ``np.rot90(., k)``; and the new grid's shape."""
    r0, r1, c0, c1 = box
    h, w = shape
    if mirror_first:
        c0, c1 = w - c1, w - c0
    for _ in range(k % 4):  # np.rot90 by one: cell (r, c) goes to (w - 1 - c, r)
        r0, r1, c0, c1 = w - c1, w - c0, r0, r1
        h, w = w, h
    return (r0, r1, c0, c1), (h, w)
