"""Triangle meshes of generated houses: walls with door/window holes, floors, ceilings, boxes.

Walls: the 2D wall solid (footprint minus room interiors) is extruded in z bands; a band between
two consecutive hole edges (door tops, window sills, ...) has the holes that span it removed, so
doors are cut up to their lintel, wide openings up to the ceiling and windows from sill to top.
Horizontal faces where the wall changes between bands (lintel undersides, window sills) close
the holes. Horizontal polygons are triangulated with shapely's constrained Delaunay triangulation.
Triangle winding: floors face +z, ceilings -z; walls and boxes are two-sided for ray casting.
"""

from __future__ import annotations

import itertools

import numpy as np
import shapely
from shapely.geometry import Polygon

from questmaps.synth.geom import polygons_of
from questmaps.synth.house import SURFACE_CLASSES

_BOX_TRIS = np.array(
    [[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
     [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]], dtype=np.int32)
_BOX_SIGNS = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=float) * 2 - 1


def triangulate(poly: shapely.Geometry) -> np.ndarray:
    """(T, 3, 2) triangles covering a polygon (holes respected), counter-clockwise."""
    tris = []
    for part in polygons_of(poly, min_area=1e-8):
        result = shapely.constrained_delaunay_triangles(part)
        coords = shapely.get_coordinates(shapely.get_parts(result))
        if len(coords):
            tris.append(coords.reshape(-1, 4, 2)[:, :3])
    if not tris:
        return np.zeros((0, 3, 2))
    t = np.concatenate(tris)
    e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    cw = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    t[cw] = t[cw][:, [0, 2, 1]]
    return t


class MeshBuilder:
    """Accumulates triangles with a surface class (``SURFACE_CLASSES``) and a room id each."""

    def __init__(self) -> None:
        self._v: list[np.ndarray] = []
        self._t: list[np.ndarray] = []
        self._cls: list[np.ndarray] = []
        self._room: list[np.ndarray] = []
        self._n = 0

    def add(self, vertices: np.ndarray, triangles: np.ndarray, cls: str, room: int) -> None:
        """Append (V, 3) vertices and (T, 3) local indices."""
        if len(triangles) == 0:
            return
        self._v.append(np.asarray(vertices, np.float64))
        self._t.append(np.asarray(triangles, np.int64) + self._n)
        self._cls.append(np.full(len(triangles), SURFACE_CLASSES[cls], np.uint8))
        self._room.append(np.full(len(triangles), room, np.int32))
        self._n += len(vertices)

    def add_horizontal(self, poly: shapely.Geometry, z: float, cls: str, room: int,
                       up: bool = True) -> None:
        """A horizontal surface at height ``z`` (m) over ``poly``, facing +z if ``up``."""
        t = triangulate(poly)
        if not up:
            t = t[:, [0, 2, 1]]
        v = np.concatenate([t.reshape(-1, 2), np.full((t.size // 2, 1), z)], axis=1)
        self.add(v, np.arange(len(v)).reshape(-1, 3), cls, room)

    def add_box(self, center: np.ndarray, yaw: float, half: np.ndarray, cls: str, room: int) -> None:
        """A box (12 triangles): centre (3,), yaw about +z (rad), half extents (3,)."""
        c, s = np.cos(yaw), np.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.add_box_rot(center, rot, half, cls, room)

    def add_box_rot(self, center: np.ndarray, rotation: np.ndarray, half: np.ndarray, cls: str,
                    room: int) -> None:
        v = np.asarray(center) + (_BOX_SIGNS * np.asarray(half)) @ np.asarray(rotation).T
        self.add(v, _BOX_TRIS, cls, room)

    def add_vertical_rings(self, poly: shapely.Geometry, z0: float, z1: float, cls: str,
                           room: int) -> None:
        """Vertical faces along every ring edge of ``poly`` from ``z0`` to ``z1``."""
        rings = []
        for part in polygons_of(poly, min_area=1e-8):
            rings.append(np.asarray(part.exterior.coords)[:, :2])
            rings.extend(np.asarray(r.coords)[:, :2] for r in part.interiors)
        for ring in rings:
            a, b = ring[:-1], ring[1:]
            k = len(a)
            v = np.concatenate([np.c_[a, np.full(k, z0)], np.c_[b, np.full(k, z0)],
                                np.c_[b, np.full(k, z1)], np.c_[a, np.full(k, z1)]])
            i = np.arange(k)
            tris = np.concatenate([np.stack([i, i + k, i + 2 * k], 1),
                                   np.stack([i, i + 2 * k, i + 3 * k], 1)])
            self.add(v, tris, cls, room)

    def add_walls(self, walls: shapely.Geometry, *, floor_z: float, ceiling_z: float,
                  holes: list[tuple[Polygon, float, float]]) -> None:
        """Extrude the wall solid from ``floor_z`` to ``ceiling_z`` with holes (cutter, z0, z1)
        given in world z; a hole's z range is clipped to the wall."""
        holes = [(c, max(z0, floor_z), min(z1, ceiling_z)) for c, z0, z1 in holes]
        breaks = sorted({floor_z, ceiling_z} | {z for _, z0, z1 in holes for z in (z0, z1)})
        bands = [(a, b) for a, b in itertools.pairwise(breaks) if b - a > 1e-4]
        solids = []
        for za, zb in bands:
            cut = [c for c, z0, z1 in holes if z0 <= za + 1e-6 and z1 >= zb - 1e-6]
            solid = walls.difference(shapely.union_all(cut)) if cut else walls
            solids.append(solid)
            self.add_vertical_rings(solid, za, zb, "wall", -1)
        for k in range(1, len(bands)):
            change = solids[k - 1].symmetric_difference(solids[k])
            if not change.is_empty and change.area > 1e-6:
                self.add_horizontal(change, bands[k][0], "wall", -1)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(vertices float32 (V, 3), triangles int32 (T, 3), class uint8 (T,), room int32 (T,))."""
        if not self._t:
            return (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32),
                    np.zeros(0, np.uint8), np.zeros(0, np.int32))
        return (np.concatenate(self._v).astype(np.float32), np.concatenate(self._t).astype(np.int32),
                np.concatenate(self._cls), np.concatenate(self._room))
