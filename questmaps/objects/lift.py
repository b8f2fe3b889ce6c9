"""From a 2D mask in a posed depth frame to the 3D points of one object detection.

Steps as ConceptGraphs does them: back-project the depth under the mask with the pinhole
intrinsics (OpenCV camera: x right, y down, z forward) and the camera-to-world pose, voxel
downsample (one averaged point per occupied voxel), then keep the largest DBSCAN cluster (it cuts
the background that bleeds through mask edges and mixed-depth pixels).
"""

from __future__ import annotations

import numpy as np

from questmaps.o3d import o3d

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


def voxel_downsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """float32 (m, 3): the mean of the points in each occupied voxel of side ``voxel_m``.

    Voxel hashing: integer voxel coordinates packed into one int64 key, grouped with ``np.unique``.
    """
    if len(points) == 0 or voxel_m <= 0:
        return np.asarray(points, np.float32).reshape(-1, 3)
    cells = np.floor(points / voxel_m).astype(np.int64)
    cells -= cells.min(axis=0)
    dims = cells.max(axis=0) + 1
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    out = np.empty((len(counts), 3), np.float32)
    for axis in range(3):  # three weighted bincounts: a per-voxel mean without a loop over points
        out[:, axis] = np.bincount(inverse, weights=points[:, axis], minlength=len(counts)) / counts
    return out


def largest_cluster(points: np.ndarray, *, eps: float, min_points: int) -> np.ndarray:
    """The points of the largest DBSCAN cluster (open3d ``cluster_dbscan``).

    As ConceptGraphs: when every point is noise, or the largest cluster has under 5 points, the
    points come back unchanged.
    """
    if len(points) < max(min_points, 1):
        return points
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    labels = np.asarray(pcd.cluster_dbscan(eps=eps, min_points=min_points, print_progress=False))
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
