"""How well a scene's frames agree with its point cloud: a check of the camera conventions.

Each dataset states its own camera frame, image origin and depth units; one wrong guess puts the
back-projected depth metres away from the scan. The median distance from back-projected depth
pixels to the nearest scene point is a few centimetres when poses, intrinsics and depth scale
are right, and a large fraction of the room size when one of them is wrong.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree


def backproject(depth_m: np.ndarray, K: np.ndarray, pose: np.ndarray, *, step: int = 1) -> np.ndarray:
    """World points float64 (n, 3) of the valid pixels of every ``step``-th row and column.

    depth_m: float (H, W) z-depth in metres (NaN / <= 0: none); K (3, 3); pose (4, 4)
    camera-to-world, OpenCV camera."""
    h, w = depth_m.shape
    v, u = np.mgrid[0:h:step, 0:w:step]
    z = depth_m[v, u]
    ok = np.isfinite(z) & (z > 0)
    u, v, z = u[ok], v[ok], z[ok].astype(np.float64)
    cam = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
    return cam @ pose[:3, :3].T + pose[:3, 3]


def frames_cloud_error(scene_dir: str | Path, *, max_frames: int = 10, pixels_per_frame: int = 2000) -> float | None:
    """Median distance (m) from the depth of up to ``max_frames`` evenly spread frames of a scene
    folder to its points; None when the scene has no frames, no points or no valid depth."""
    from questmaps.io.frames import has_frames, load_frame, read_frames_index
    from questmaps.io.scene_folder import read_scene

    scene_dir = Path(scene_dir)
    if not has_frames(scene_dir):
        return None
    scene = read_scene(scene_dir)
    if len(scene.points) == 0:
        return None
    index = read_frames_index(scene_dir / "frames")
    picks = np.unique(np.linspace(0, len(index.frames) - 1, min(max_frames, len(index.frames))).astype(int))
    pts = []
    for k in picks:
        f = load_frame(index, index.frames[k])
        step = max(1, int(np.sqrt(f.depth_m.size / pixels_per_frame)))
        pts.append(backproject(f.depth_m, f.K, f.pose, step=step))
    pts = np.concatenate(pts) if pts else np.zeros((0, 3))
    if len(pts) == 0:
        return None
    dist, _ = cKDTree(scene.points).query(pts, k=1)
    return float(np.median(dist))
