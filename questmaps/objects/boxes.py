"""Oriented 3D boxes of objects: fitting to points, corners, footprints and 3D IoU.

Objects indoors stand on floors, so the box fitted to an object's points is gravity-aligned: its
third axis is world +z, its footprint the minimum-area rectangle of the points' XY (shapely), its
height their z range. 3D IoU of two boxes is footprint IoU (shapely) times height overlap, exact for
boxes with a vertical axis (every generated and fused box) and, for a tilted box, computed on its
corners' XY hull and z range (a slight over-estimate of its volume).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from questmaps.errors import InputError

_MIN_EXTENT_M = 1e-3  # a flat or single-point object still gets a box with a volume

# the eight corners of a unit cube centred on 0, as signs along each axis
_CORNER_SIGNS = np.array(
    [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], np.float64
)


@dataclass(frozen=True)
class OrientedBox:
    """A box in world metres.

    center: float64 (3,) box centre, world frame (m, z up).
    axes: float64 (3, 3) rotation; column k is the unit direction of the box's k-th axis in the world
        frame (gravity-aligned fits: columns 0 and 1 horizontal, 0 the longer side, 2 = +z).
    extent: float64 (3,) full side lengths (m) along those axes (not half sizes).
    """

    center: np.ndarray
    axes: np.ndarray
    extent: np.ndarray

    @property
    def volume(self) -> float:
        return float(np.prod(self.extent))

    def corners(self) -> np.ndarray:
        """float64 (8, 3) world coordinates of the corners."""
        return self.center + (_CORNER_SIGNS * (self.extent / 2)) @ self.axes.T

    def footprint(self) -> Polygon:
        """The XY outline (world metres): the convex hull of the corners' XY."""
        return shapely.convex_hull(shapely.multipoints(self.corners()[:, :2]))

    def z_range(self) -> tuple[float, float]:
        z = self.corners()[:, 2]
        return float(z.min()), float(z.max())

    @classmethod
    def from_half_extents(cls, center, rotation, half_extents) -> OrientedBox:
        """From the ``ObjectGT`` convention (rotation columns = axes, half sizes)."""
        return cls(
            center=np.asarray(center, np.float64).reshape(3),
            axes=np.asarray(rotation, np.float64).reshape(3, 3),
            extent=2 * np.asarray(half_extents, np.float64).reshape(3),
        )

    @classmethod
    def from_yaw(cls, center, size, yaw: float = 0.0) -> OrientedBox:
        """A gravity-aligned box: ``size`` (3,) full lengths, turned by ``yaw`` (rad) about +z."""
        c, s = np.cos(yaw), np.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return cls(np.asarray(center, np.float64).reshape(3), rot, np.asarray(size, np.float64).reshape(3))


def fit_gravity_box(points: np.ndarray) -> OrientedBox:
    """The gravity-aligned box around ``points`` (float (n, 3) world metres, n >= 1).

    Footprint: shapely's minimum rotated rectangle of the XY; height: the z range. Degenerate
    footprints (one point, a line) get ``_MIN_EXTENT_M`` across.
    """
    pts = np.asarray(points, np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise InputError(f"a box needs (n >= 1, 3) points, got shape {pts.shape}")
    z0, z1 = float(pts[:, 2].min()), float(pts[:, 2].max())
    rect = shapely.minimum_rotated_rectangle(shapely.multipoints(pts[:, :2]))
    if isinstance(rect, Polygon) and not rect.is_empty:
        ring = np.asarray(rect.exterior.coords)[:4]
        e0, e1 = ring[1] - ring[0], ring[2] - ring[1]
        centre_xy = ring.mean(axis=0)
    else:  # a point or a segment
        coords = np.asarray(rect.coords) if not rect.is_empty else pts[:1, :2]
        e0 = coords[-1] - coords[0]
        e1 = np.zeros(2)
        centre_xy = coords.mean(axis=0)
    l0, l1 = float(np.linalg.norm(e0)), float(np.linalg.norm(e1))
    if l1 > l0:
        e0, e1, l0, l1 = e1, e0, l1, l0
    d0 = e0 / l0 if l0 > 1e-12 else np.array([1.0, 0.0])
    if d0[0] < 0 or (abs(d0[0]) < 1e-12 and d0[1] < 0):  # one canonical direction per box
        d0 = -d0
    axes = np.array([[d0[0], -d0[1], 0.0], [d0[1], d0[0], 0.0], [0.0, 0.0, 1.0]])
    extent = np.maximum([l0, l1, z1 - z0], _MIN_EXTENT_M)
    center = np.array([centre_xy[0], centre_xy[1], (z0 + z1) / 2])
    return OrientedBox(center=center, axes=axes, extent=extent)


def box_overlap_matrices(a: list[OrientedBox], b: list[OrientedBox]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(intersection volume (len(a), len(b)) m3, volumes of a (len(a),), volumes of b (len(b),)):
    footprint intersection area (shapely) x z overlap."""
    if not a or not b:
        return np.zeros((len(a), len(b))), np.zeros(len(a)), np.zeros(len(b))
    fa = np.array([x.footprint() for x in a], dtype=object)
    fb = np.array([x.footprint() for x in b], dtype=object)
    za = np.array([x.z_range() for x in a])
    zb = np.array([x.z_range() for x in b])
    dz = np.clip(np.minimum(za[:, None, 1], zb[None, :, 1]) - np.maximum(za[:, None, 0], zb[None, :, 0]), 0, None)
    # footprints are intersected only where their bounds overlap and the heights do (every other
    # pair has no common volume): a map's boxes mostly lie apart, and a full N x N of polygon
    # intersections took 4 s for 1000 boxes
    ba, bb = shapely.bounds(fa), shapely.bounds(fb)
    near = ((dz > 0) & (ba[:, None, 0] <= bb[None, :, 2]) & (bb[None, :, 0] <= ba[:, None, 2])
            & (ba[:, None, 1] <= bb[None, :, 3]) & (bb[None, :, 1] <= ba[:, None, 3]))
    ii, jj = np.nonzero(near)
    inter_xy = np.zeros((len(a), len(b)))
    if len(ii):
        inter_xy[ii, jj] = shapely.area(shapely.intersection(fa[ii], fb[jj]))
    vol_a = shapely.area(fa) * (za[:, 1] - za[:, 0])
    vol_b = shapely.area(fb) * (zb[:, 1] - zb[:, 0])
    return inter_xy * dz, vol_a, vol_b


def box_iou_matrix(a: list[OrientedBox], b: list[OrientedBox]) -> np.ndarray:
    """float64 (len(a), len(b)) 3D IoU: footprint intersection area x z overlap over the union volume."""
    inter, vol_a, vol_b = box_overlap_matrices(a, b)
    union = vol_a[:, None] + vol_b[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def box_from_corners(corners: np.ndarray) -> OrientedBox:
    """The box whose eight corners (float (8, 3), any order) are given, e.g. open3d's box points.

    Axes are the three mutually perpendicular edges at the first corner (of the six vectors to the
    corners that are not opposite it, the other three are face diagonals); raises ``InputError``
    when the points do not form a rectangular box.
    """
    pts = np.asarray(corners, np.float64)
    if pts.shape != (8, 3) or not np.isfinite(pts).all():
        raise InputError(f"a box needs 8 finite corners (8, 3), got shape {pts.shape}")
    center = pts.mean(axis=0)
    d = pts[1:] - pts[0]
    lengths_all = np.linalg.norm(d, axis=1)
    if (lengths_all < 1e-9).any():
        raise InputError("box corners coincide")
    near = d[np.argsort(lengths_all)[:6]]  # all but the opposite corner (the longest diagonal)
    unit = near / np.linalg.norm(near, axis=1, keepdims=True)
    cos = np.abs(unit @ unit.T)
    triples = [(i, j, k) for i in range(6) for j in range(i + 1, 6) for k in range(j + 1, 6)]
    worst = [max(cos[i, j], cos[i, k], cos[j, k]) for i, j, k in triples]
    best = int(np.argmin(worst))
    if worst[best] > 1e-3:
        raise InputError("box corners are not a rectangular box")
    edges = near[list(triples[best])]
    if not np.allclose(pts[0] + edges.sum(axis=0), pts[0] + d[np.argmax(lengths_all)], atol=1e-4 * max(1.0, lengths_all.max())):
        raise InputError("box corners are not a rectangular box")
    lengths = np.linalg.norm(edges, axis=1)
    axes = (edges / lengths[:, None]).T.copy()
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    return OrientedBox(center=center, axes=axes, extent=lengths)
