"""Instances cut by inner tile borders, stitched across the tiles they cross.

A raster larger than the model input goes through overlapping tiles. An instance that fits in a
tile comes out whole in one of them; one longer than a tile (a corridor along a 60 m office floor)
comes out only as pieces, each cut by a tile border. Pieces of one class from two tiles are one
instance when their masks agree where the two windows overlap: at least ``agree`` of the smaller
piece's cells there are in both. Groups (union-find over such pairs) become one detection: mask
probability the maximum of its pieces, score their area-weighted mean, box the union. A group
mostly covered (``covered``) by a whole instance of its class is that instance seen cut: dropped.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


def stitch_pieces(labels: np.ndarray, scores: np.ndarray, probs: np.ndarray, boxes: np.ndarray,
                  windows: np.ndarray, *, whole_masks: list[np.ndarray], whole_labels: np.ndarray,
                  thr: float = 0.5, agree: float = 0.5, covered: float = 0.8):
    """Stitch cut pieces.

    labels int (N,), scores float (N,), probs float32 (N, H, W) on the raster grid, boxes float
    (N, 4) x1 y1 x2 y2 in raster cells, windows int (N, 4) r0 r1 c0 c1: the raster cells of the
    tile each piece came from. whole_masks / whole_labels: the uncut instances (bool (H, W)).
    Returns (labels, scores, probs, boxes) of the stitched instances.
    """
    n = len(labels)
    if n == 0:
        return labels, scores, probs, boxes
    binm = probs > thr
    area = binm.sum(axis=(1, 2)).astype(np.float64)
    rows, cols = [], []
    for i in range(n):
        for j in range(i + 1, n):
            if labels[i] != labels[j] or (windows[i] == windows[j]).all():
                continue
            r0, r1 = max(windows[i, 0], windows[j, 0]), min(windows[i, 1], windows[j, 1])
            c0, c1 = max(windows[i, 2], windows[j, 2]), min(windows[i, 3], windows[j, 3])
            if r1 <= r0 or c1 <= c0:
                continue
            a, b = binm[i, r0:r1, c0:c1], binm[j, r0:r1, c0:c1]
            small = min(int(a.sum()), int(b.sum()))
            if small and np.count_nonzero(a & b) >= agree * small:
                rows.append(i)
                cols.append(j)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, group = connected_components(graph, directed=False)
    out_l, out_s, out_p, out_b = [], [], [], []
    for g in np.unique(group):
        k = np.flatnonzero(group == g)
        prob = probs[k].max(axis=0)
        mask = prob > thr
        m = int(mask.sum())
        if m == 0:
            continue
        same = [w for w, lab in zip(whole_masks, whole_labels) if lab == labels[k[0]]]
        if any(np.count_nonzero(w & mask) >= covered * m for w in same):
            continue
        out_l.append(int(labels[k[0]]))
        out_s.append(float(np.average(scores[k], weights=np.maximum(area[k], 1.0))))
        out_p.append(prob)
        bx = boxes[k]
        out_b.append([bx[:, 0].min(), bx[:, 1].min(), bx[:, 2].max(), bx[:, 3].max()])
    shape = probs.shape[1:]
    return (np.asarray(out_l, np.int64), np.asarray(out_s, np.float32),
            np.stack(out_p) if out_p else np.zeros((0, *shape), np.float32),
            np.asarray(out_b, np.float32).reshape(-1, 4))
