"""Tiny synthetic scans for the point-cloud, level and raster tests: box rooms with a doorway.

Surfaces are sampled uniformly (``density`` points per m²) with Gaussian noise; no ray casting.
"""

from __future__ import annotations

import numpy as np
from shapely.geometry import box

from questmaps.scene import Level, RoomGT, Scene, TransitionGT

WALL_T = 0.1  # wall thickness (m)
DOOR_W = 0.9
DOOR_H = 2.05


def _rect(rng, n, x0, x1, y0, y1, z0, z1, axis):
    """n points on an axis-aligned rectangle; ``axis`` is the constant coordinate (0, 1 or 2)."""
    u = rng.uniform(size=(n, 3))
    lo = np.array([x0, y0, z0])
    hi = np.array([x1, y1, z1])
    p = lo + u * (hi - lo)
    p[:, axis] = lo[axis]
    return p


def _n(area, density):
    return max(1, int(area * density))


def box_storey(
    rng: np.random.Generator,
    *,
    floor_z: float = 0.0,
    height: float = 2.6,
    split_x: float = 4.0,
    size: tuple[float, float] = (7.0, 3.5),
    density: float = 300.0,
    ceiling: bool = True,
    furniture: bool = True,
    door_y: float = 1.2,
    lintel: bool = True,
) -> np.ndarray:
    """One storey: two rooms [0, split_x] and [split_x, W] x [0, D], a door in the shared wall."""
    w, d = size
    z0, z1 = floor_z, floor_z + height
    parts = [_rect(rng, _n(w * d, density), 0, w, 0, d, z0, z0, 2)]
    if ceiling:
        parts.append(_rect(rng, _n(w * d, density), 0, w, 0, d, z1, z1, 2))
    # outer walls
    parts.append(_rect(rng, _n(w * height, density), 0, w, 0, 0, z0, z1, 1))
    parts.append(_rect(rng, _n(w * height, density), 0, w, d, d, z0, z1, 1))
    parts.append(_rect(rng, _n(d * height, density), 0, 0, 0, d, z0, z1, 0))
    parts.append(_rect(rng, _n(d * height, density), w, w, 0, d, z0, z1, 0))
    # the shared wall, both faces, with a door gap (lintel above it up to the ceiling)
    for x in (split_x - WALL_T / 2, split_x + WALL_T / 2):
        parts.append(_rect(rng, _n(door_y * height, density), x, x, 0, door_y, z0, z1, 0))
        rest = d - door_y - DOOR_W
        parts.append(_rect(rng, _n(rest * height, density), x, x, door_y + DOOR_W, d, z0, z1, 0))
        if lintel:
            top = height - DOOR_H
            parts.append(
                _rect(rng, _n(DOOR_W * top, density), x, x, door_y, door_y + DOOR_W, z0 + DOOR_H, z1, 0)
            )
    if furniture:  # a table (top at 0.75 m) and a bed (top at 0.5 m): small horizontal areas
        for cx, cy, sx, sy, top in ((1.5, 1.5, 1.2, 0.8, 0.75), (5.5, 2.0, 1.4, 2.0, 0.5)):
            parts.append(
                _rect(rng, _n(sx * sy, density), cx - sx / 2, cx + sx / 2, cy - sy / 2,
                      cy + sy / 2, z0 + top, z0 + top, 2)
            )
            parts.append(
                _rect(rng, _n(sx * top, density), cx - sx / 2, cx + sx / 2, cy - sy / 2,
                      cy - sy / 2, z0, z0 + top, 1)
            )
    return np.concatenate(parts)


def add_noise(rng: np.random.Generator, pts: np.ndarray, sigma: float, outlier_share: float = 0.0):
    pts = pts + rng.normal(scale=sigma, size=pts.shape)
    n_out = int(outlier_share * len(pts))
    if n_out:
        lo, hi = pts.min(0), pts.max(0)
        pts = np.concatenate([pts, rng.uniform(lo, hi, size=(n_out, 3))])
    return pts.astype(np.float32)


def house_points(
    seed: int = 0,
    *,
    storeys: int = 1,
    height: float = 2.6,
    slab: float = 0.25,
    base_z: float = 0.0,
    noise: float = 0.005,
    outliers: float = 0.0,
    stairs: bool = False,
    **storey_kw,
) -> tuple[np.ndarray, list[Level]]:
    """A 1..n-storey scan of stacked two-room storeys and its true levels."""
    rng = np.random.default_rng(seed)
    parts, levels = [], []
    for k in range(storeys):
        fz = base_z + k * (height + slab)
        parts.append(box_storey(rng, floor_z=fz, height=height, **storey_kw))
        ceiling = storey_kw.get("ceiling", True)
        levels.append(Level(k, fz, fz + height if ceiling else None))
    if stairs and storeys > 1:  # a straight flight along y in the first room: 0.18 m risers
        density = storey_kw.get("density", 300.0)
        rise, run = 0.18, 0.28
        steps = int((height + slab) / rise)
        for s in range(steps):
            z = base_z + (s + 1) * rise
            y0 = 0.2 + s * run
            parts.append(_rect(rng, _n(0.9 * run, density), 0.2, 1.1, y0, y0 + run, z, z, 2))
    return add_noise(rng, np.concatenate(parts), noise, outliers), levels


def two_room_gt_scene(seed: int = 0, **kw) -> Scene:
    """A one-storey two-room scan with its rooms, the doorway and the level as ground truth."""
    pts, levels = house_points(seed, **kw)
    w, d = kw.get("size", (7.0, 3.5))
    sx = kw.get("split_x", 4.0)
    dy = kw.get("door_y", 1.2)
    rooms = [
        RoomGT(0, 0, "kitchen", box(0, 0, sx - WALL_T / 2, d)),
        RoomGT(1, 0, "living room", box(sx + WALL_T / 2, 0, w, d)),
    ]
    door = TransitionGT(
        0, 0, box(sx - WALL_T / 2, dy, sx + WALL_T / 2, dy + DOOR_W), 0, 1, "opening",
        kw.get("lintel", True),
    )
    return Scene(f"box_{seed}", pts, None, levels, rooms, [door], [], {"seed": seed})


def tilt(points: np.ndarray, degrees: float, axis=(1.0, 0.3, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Rotate points about a horizontal axis through the origin; returns (points, R)."""
    from scipy.spatial.transform import Rotation

    a = np.asarray(axis, float)
    rot = Rotation.from_rotvec(np.deg2rad(degrees) * a / np.linalg.norm(a)).as_matrix()
    return (points @ rot.T).astype(np.float32), rot
