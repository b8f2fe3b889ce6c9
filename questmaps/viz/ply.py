"""Coloured PLY clouds for 3D viewers (MeshLab, CloudCompare, open3d): by room or by similarity.

Points are the bundle's downsampled cloud (world metres, z up); written with open3d as binary PLY.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from questmaps.errors import BundleError
from questmaps.io.atomic import atomic_path
from questmaps.topomap.records import MapBundle
from questmaps.viz.heatmap import similarity_colors
from questmaps.viz.overview import room_colors

OUTSIDE_GREY = np.array([0.6, 0.6, 0.6])


def write_ply(points: np.ndarray, colors: np.ndarray, path: str | Path) -> Path:
    """Write float (M, 3) metres with float (M, 3) RGB in [0, 1] as a binary PLY (atomically)."""
    from questmaps.o3d import o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    pc.colors = o3d.utility.Vector3dVector(np.clip(np.asarray(colors, np.float64), 0, 1))
    path = Path(path)
    with atomic_path(path) as tmp:
        # open3d picks the format from the extension, so the temporary name must end in .ply
        if not o3d.io.write_point_cloud(str(tmp), pc, write_ascii=False):
            raise OSError(f"open3d could not write {path}")
    return path


def _require_points(bundle: MapBundle) -> None:
    if bundle.points is None or len(bundle.points) == 0:
        raise BundleError("the bundle stores no point cloud (points.npz), so no PLY can be drawn")


def write_room_ply(bundle: MapBundle, path: str | Path) -> Path:
    """The cloud coloured by room (the overview's palette); points outside every room grey."""
    _require_points(bundle)
    palette = room_colors([r.room_id for r in bundle.rooms])
    colors = np.tile(OUTSIDE_GREY, (len(bundle.points), 1))
    for rid, c in palette.items():
        colors[bundle.point_rooms == rid] = c
    return write_ply(bundle.points, colors, path)


def write_query_ply(bundle: MapBundle, scores: dict[int, float], path: str | Path) -> Path:
    """The cloud coloured blue -> green -> yellow by each room's similarity (see ``heatmap``)."""
    _require_points(bundle)
    return write_ply(bundle.points, similarity_colors(scores, bundle.point_rooms), path)
