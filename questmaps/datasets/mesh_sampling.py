"""Triangle meshes (PLY) -> point clouds by uniform surface sampling at a set density.

Real datasets ship meshes (Matterport3D region and house meshes, ScanNet reconstructions) where
the pipeline expects a scan: sampling by area gives a point density that does not depend on the
mesh's triangle sizes, as a scanner's would not.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from questmaps.errors import InputError


@dataclass(frozen=True)
class MeshPoints:
    """Points sampled from one mesh.

    points: float32 (N, 3) metres, the mesh's frame. colors: uint8 (N, 3) RGB or None when the
    mesh has no vertex colours. area_m2: the mesh's surface area.
    """

    points: np.ndarray
    colors: np.ndarray | None
    area_m2: float


def read_mesh(path: str | Path):
    """An open3d TriangleMesh from a PLY/OBJ file. ``InputError`` naming the file when it is
    missing, unreadable or has no triangles."""
    from questmaps.o3d import o3d

    path = Path(path)
    if not path.is_file():
        raise InputError("mesh file not found", path)
    try:
        mesh = o3d.io.read_triangle_mesh(str(path))
    except RuntimeError as exc:  # open3d raises RuntimeError on corrupt files
        raise InputError(f"unreadable mesh ({exc})", path) from None
    if len(mesh.triangles) == 0:
        raise InputError("mesh has no triangles (corrupt, truncated or not a mesh)", path)
    verts = np.asarray(mesh.vertices)
    if not np.isfinite(verts).all():
        raise InputError("mesh has NaN/inf vertex coordinates", path)
    return mesh


def sample_mesh(path: str | Path, *, density: float, seed: int = 0, max_points: int = 20_000_000) -> MeshPoints:
    """Sample ``density`` points per m2 of surface uniformly (by triangle area) from a mesh file.

    At least one point per mesh; ``max_points`` caps huge meshes (a warning-free clamp: the
    density is then lower). Colours come from the vertex colours when the mesh has them.
    """
    from questmaps.o3d import o3d

    if density <= 0:
        raise InputError(f"density must be > 0 points per m2, got {density}")
    mesh = read_mesh(path)
    area = float(mesh.get_surface_area())
    n = int(min(max(1, round(area * density)), max_points))
    o3d.utility.random.seed(seed)
    pcd = mesh.sample_points_uniformly(number_of_points=n)
    points = np.asarray(pcd.points, np.float32)
    colors = None
    if mesh.has_vertex_colors():
        colors = np.clip(np.asarray(pcd.colors) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return MeshPoints(points, colors, area)


def mesh_vertices(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """The vertices of a mesh file: float32 (V, 3) and uint8 (V, 3) RGB (or None)."""
    mesh = read_mesh(path)
    points = np.asarray(mesh.vertices, np.float32)
    colors = None
    if mesh.has_vertex_colors():
        colors = np.clip(np.asarray(mesh.vertex_colors) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return points, colors
