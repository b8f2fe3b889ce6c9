"""From a 2D mask in a posed depth frame to the 3D points of one object detection.

Steps as ConceptGraphs does them: back-project the depth under the mask with the pinhole
intrinsics (OpenCV camera: x right, y down, z forward) and the camera-to-world pose, voxel
downsample (one averaged point per occupied voxel), then keep the largest DBSCAN cluster (it cuts
the background that bleeds through mask edges and mixed-depth pixels).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

_MIN_LARGEST_CLUSTER = 5  # a largest cluster smaller than this keeps every point (ConceptGraphs)


def backproject(
    depth_m: np.ndarray, mask: np.ndarray, K: np.ndarray, pose: np.ndarray, *, max_depth_m: float | None = None
) -> np.ndarray:
    """float32 (n, 3) world points under ``mask``.

    depth_m: float (H, W) metres along the optical axis, NaN or <= 0 where missing.
    mask: bool (H, W). K: (3, 3) pinhole intrinsics (pixels). pose: (4, 4) camera-to-world.
    Pixels without depth, or deeper than ``max_depth_m``, give no point.
    """
    valid = mask & (depth_m > 0)  # NaN compares False
    if max_depth_m is not None:
        valid &= depth_m <= max_depth_m
    v, u = np.nonzero(valid)
    z = depth_m[v, u].astype(np.float64)
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    cam = np.stack([x, y, z], axis=1)
    return (cam @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32)


def median_depth(depth_m: np.ndarray, size: int) -> np.ndarray:
    """float32 (H, W): ``depth_m`` (metres, NaN or <= 0 where missing) through a ``size`` x ``size``
    median filter (odd; 0 or 1 returns it as it is); missing pixels stay missing, and a window
    with mostly missing depth around a pixel takes it out (a median of zeros).

    OpenCV's ``medianBlur`` for windows of 3 and 5 (float32, under a millisecond at 320 x 240),
    ``scipy.ndimage.median_filter`` for larger ones.
    """
    if size <= 1:
        return depth_m
    d = np.asarray(depth_m, np.float32)
    missing = ~(d > 0)  # NaN included
    filled = np.where(missing, np.float32(0.0), d)
    if size <= 5:
        import cv2

        out = cv2.medianBlur(filled, size)
    else:
        from scipy import ndimage

        out = ndimage.median_filter(filled, size=size, mode="nearest")
    out = out.astype(np.float32, copy=False)
    out[missing | ~(out > 0)] = np.nan
    return out


def _voxel_groups(points: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(inverse int64 (n,): the voxel of each point, counts int64 (m,): points per voxel) for the
    occupied voxels of side ``voxel_m``; voxel hashing (integer coordinates packed into one int64
    key, grouped with ``np.unique``). Only the first three columns (x, y, z) place a point."""
    cells = np.floor(points[:, :3] / voxel_m).astype(np.int64)
    cells -= cells.min(axis=0)
    dims = cells.max(axis=0) + 1
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    return inverse.reshape(-1), counts


def _group_means(points: np.ndarray, inverse: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """float64 (m, k): the mean of the rows (n, k) of each group (a weighted bincount per column)."""
    m = len(counts)
    return np.stack([np.bincount(inverse, weights=points[:, k], minlength=m) for k in range(points.shape[1])], 1) \
        / counts[:, None]


def voxel_downsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """float32 (m, k): the mean of the points in each occupied voxel of side ``voxel_m``.

    points: float (n, k >= 3); x, y, z place a point in its voxel, and any further columns (a
    per-point attribute, such as the range it was seen from) are averaged with them.
    """
    if len(points) == 0 or voxel_m <= 0:
        pts = np.asarray(points, np.float32)
        return pts.reshape(-1, pts.shape[1] if pts.ndim == 2 else 3)
    inverse, counts = _voxel_groups(points, voxel_m)
    return _group_means(points, inverse, counts).astype(np.float32)


def dbscan_labels(points: np.ndarray, *, eps: float, min_points: int) -> np.ndarray:
    """int64 (n,) DBSCAN cluster labels of float (n, k >= 3) points (x, y, z first), -1 for noise.

    DBSCAN as open3d's ``cluster_dbscan`` defines it (a point is core when ``min_points`` points,
    itself included, lie within ``eps``; core points within ``eps`` share a cluster; other points
    within ``eps`` of a core point join it), run on the points pooled in voxels of ``eps / 2``:
    each occupied voxel is one point at its mean, weighted by how many points it holds, so its
    neighbourhood count is the sum of the weights within ``eps``. Every point takes its voxel's
    label. Pooling moves a point by at most a quarter of ``eps`` (a voxel's half diagonal is 0.43
    ``eps``), which changes little of what the largest cluster keeps, and it cuts the neighbour
    pairs about tenfold on surfaces downsampled finer than ``eps``. Vectorised: one scipy cKDTree
    pair query and sparse connected components, no Python loop over points.
    """
    n = len(points)
    labels = np.full(n, -1, np.int64)
    if n == 0:
        return labels
    pts = np.asarray(points, np.float64)[:, :3]
    inverse, weight = _voxel_groups(pts, eps / 2)
    m = len(weight)
    centre = _group_means(pts, inverse, weight)
    pairs = cKDTree(centre).query_pairs(eps, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    count = weight + np.bincount(i, weights=weight[j], minlength=m) + np.bincount(j, weights=weight[i], minlength=m)
    core = count >= max(min_points, 1)
    if not core.any():
        return labels
    vlab = np.full(m, -1, np.int64)
    both = core[i] & core[j]
    idx = np.flatnonzero(core)
    pos = np.full(m, -1, np.int64)
    pos[idx] = np.arange(len(idx))
    graph = coo_matrix((np.ones(int(both.sum()), np.int8), (pos[i[both]], pos[j[both]])),
                       shape=(len(idx), len(idx)))
    vlab[idx] = connected_components(graph, directed=False)[1]
    # border voxels: the cluster of a core neighbour (the later pair wins, deterministically)
    a = core[i] & ~core[j]
    vlab[j[a]] = vlab[i[a]]
    b = core[j] & ~core[i]
    vlab[i[b]] = vlab[j[b]]
    return vlab[inverse]


def largest_cluster(points: np.ndarray, *, eps: float, min_points: int) -> np.ndarray:
    """The points of the largest DBSCAN cluster (``dbscan_labels``).

    As ConceptGraphs: when every point is noise, or the largest cluster has under 5 points, the
    points come back unchanged.
    """
    if len(points) < max(min_points, 1):
        return points
    labels = dbscan_labels(points, eps=eps, min_points=min_points)
    kept = labels[labels >= 0]
    if kept.size == 0:
        return points
    biggest = np.bincount(kept).argmax()
    keep = labels == biggest
    if keep.sum() < _MIN_LARGEST_CLUSTER:
        return points
    return points[keep]


def lift_mask(
    depth_m: np.ndarray,
    mask: np.ndarray,
    K: np.ndarray,
    pose: np.ndarray,
    *,
    voxel_m: float,
    dbscan_eps: float,
    dbscan_min_points: int,
    max_depth_m: float | None = None,
) -> np.ndarray:
    """float32 (n, 3) world points of one detection: back-project, downsample, largest cluster."""
    pts = backproject(depth_m, mask, K, pose, max_depth_m=max_depth_m)
    pts = voxel_downsample(pts, voxel_m)
    return largest_cluster(pts, eps=dbscan_eps, min_points=dbscan_min_points)
