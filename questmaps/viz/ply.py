"""Coloured PLY clouds for 3D viewers (MeshLab, CloudCompare, open3d): by room or by similarity.

Points are the bundle's downsampled cloud (world metres, z up), written as binary PLY (float
coordinates, uchar colours).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from questmaps.errors import BundleError
from questmaps.topomap.records import MapBundle
from questmaps.viz.heatmap import similarity_colors
from questmaps.viz.overview import room_colors

OUTSIDE_GREY = np.array([0.6, 0.6, 0.6])


def write_ply(points: np.ndarray, colors: np.ndarray, path: str | Path) -> Path:
    """Write float (M, 3) metres with float (M, 3) RGB in [0, 1] as a binary PLY (atomically):
    float x y z and uchar red green blue (``questmaps.io.pointcloud.write_points``; no open3d)."""
    from questmaps.io.pointcloud import write_points

    rgb = np.rint(np.clip(np.asarray(colors, np.float64), 0, 1) * 255).astype(np.uint8)
    return write_points(Path(path), np.asarray(points, np.float32), rgb)


def _require_points(bundle: MapBundle) -> None:
    if bundle.points is None or len(bundle.points) == 0:
        raise BundleError("the bundle stores no point cloud (points.npz), so no PLY can be drawn")


def write_room_ply(bundle: MapBundle, path: str | Path) -> Path:
    """The cloud coloured by room (the overview's palette); points outside every room grey."""
    _require_points(bundle)
    palette = room_colors([r.room_id for r in bundle.rooms])
    rooms = np.asarray(bundle.point_rooms, np.int64)
    colors = np.tile(OUTSIDE_GREY, (len(rooms), 1))
    if palette:
        # one sorted lookup instead of a pass over the points per room
        ids = np.array(sorted(palette), np.int64)
        pos = np.clip(np.searchsorted(ids, rooms), 0, len(ids) - 1)
        hit = ids[pos] == rooms
        colors[hit] = np.array([palette[i] for i in ids])[pos[hit]]
    return write_ply(bundle.points, colors, path)


def write_query_ply(bundle: MapBundle, scores: dict[int, float], path: str | Path) -> Path:
    """The cloud coloured blue -> green -> yellow by each room's similarity (see ``heatmap``)."""
    _require_points(bundle)
    return write_ply(bundle.points, similarity_colors(scores, bundle.point_rooms), path)
