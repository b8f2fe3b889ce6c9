"""Sensor effects of a simulated scan that need no ray casting: range noise and outliers, mixed
pixels at depth edges, station registration error, and where ceiling holes are.

All functions are vectorised over the points of one station and draw only from the given rng.
"""

from __future__ import annotations

import numpy as np

from questmaps.synth.house import SURFACE_CLASSES, House


def draw_ceiling_holes(
    house: House,
    *,
    rng: np.random.Generator,
    count: int,
    radius_range: tuple[float, float] = (0.3, 1.2),
) -> np.ndarray:
    """float64 (K, 4) ceiling-hole discs (x, y, z, radius) in metres, K = ``count``.

    Centres are uniform over the ceiling area (area-weighted triangles); z is the ceiling height
    there. Empty when the house has no ceiling triangles or ``count`` is 0.
    """
    tri = np.flatnonzero(np.asarray(house.triangle_class) == SURFACE_CLASSES["ceiling"])
    if count <= 0 or len(tri) == 0:
        return np.zeros((0, 4))
    corners = np.asarray(house.vertices, np.float64)[np.asarray(house.triangles)[tri]]
    area = 0.5 * np.linalg.norm(
        np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1
    )
    if area.sum() <= 0:
        return np.zeros((0, 4))
    pick = rng.choice(len(tri), size=count, p=area / area.sum())
    a, b = rng.random(count), rng.random(count)
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    c = corners[pick]
    centre = c[:, 0] + a[:, None] * (c[:, 1] - c[:, 0]) + b[:, None] * (c[:, 2] - c[:, 0])
    radius = rng.uniform(radius_range[0], radius_range[1], count)
    return np.column_stack([centre, radius])


def in_discs(p: np.ndarray, discs: np.ndarray) -> np.ndarray:
    """bool (N,) points within any (x, y, z, r) disc in XY and within 0.5 m of its height."""
    inside = np.zeros(len(p), bool)
    for x, y, z, r in discs:
        inside |= ((p[:, 0] - x) ** 2 + (p[:, 1] - y) ** 2 <= r * r) & (np.abs(p[:, 2] - z) < 0.5)
    return inside


def noisy_points(
    origin: np.ndarray,
    d: np.ndarray,
    r: np.ndarray,
    *,
    noise_sigma: float,
    outlier_share: float,
    box: tuple[np.ndarray, np.ndarray],
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """float32 (n, 3) measured points of rays ``d`` (n, 3) with true ranges ``r`` (n,), and the
    bool (n,) outlier mask. Range noise grows with range; outliers get a wrong range along the ray,
    a fifth of them land anywhere in ``box`` (lo, hi)."""
    n = len(r)
    r_meas = rng.standard_normal(n, dtype=np.float32)
    r_meas *= noise_sigma * (1.0 + r / 10.0)
    r_meas += r
    outlier = np.zeros(n, bool)
    n_out = int(rng.binomial(n, outlier_share)) if n else 0
    out_idx = rng.choice(n, size=n_out, replace=False) if n_out else np.zeros(0, np.int64)
    r_meas[out_idx] = r[out_idx] * rng.uniform(0.05, 1.4, n_out).astype(np.float32)
    outlier[out_idx] = True
    pts = d * r_meas[:, None]
    pts += origin
    if noise_sigma > 0:
        # Uniform jitter (std 0.25 sigma): a fifth of the cost of Gaussian draws, and this small
        # component's distribution shape does not matter next to the range noise.
        jitter = rng.random((3, n), dtype=np.float32).T
        jitter -= 0.5
        jitter *= np.float32(0.25 * noise_sigma * np.sqrt(12.0))
        pts += jitter
    floating = out_idx[rng.random(n_out) < 0.2]
    if len(floating):
        pts[floating] = rng.uniform(box[0], box[1], (len(floating), 3)).astype(np.float32)
    return pts, outlier


def mix_depth_edges(t: np.ndarray, share: float, rng: np.random.Generator) -> np.ndarray:
    """Turn a ``share`` of depth-edge pixels of the (rows, cols) range grid into mixed pixels.

    A mixed pixel's range is interpolated between its own surface and its neighbour's, as when a
    laser footprint straddles an edge. Modifies ``t`` in place; returns bool mask of mixed pixels.
    """
    mixed = np.zeros(t.shape, bool)
    if share <= 0:
        return mixed
    for axis in (0, 1):
        a = np.moveaxis(t, axis, -1)
        near, far = a[..., :-1], a[..., 1:]
        with np.errstate(invalid="ignore"):
            jump = np.abs(far - near) > 0.15 + 0.02 * np.minimum(near, far)
        jump &= np.isfinite(near) & np.isfinite(far)
        cand = np.flatnonzero(jump)
        cand = cand[rng.random(len(cand)) < share]
        if len(cand) == 0:
            continue
        idx = np.unravel_index(cand, jump.shape)
        u = rng.uniform(0.15, 0.85, len(cand)).astype(np.float32)
        near_view = a[..., :-1]  # a view into t: writes land in t
        near_view[idx] = near[idx] + u * (far[idx] - near[idx])
        np.moveaxis(mixed, axis, -1)[..., :-1][idx] = True
    return mixed


def small_rotation(rng: np.random.Generator, sigma_deg: float) -> np.ndarray:
    """(3, 3) rotation: yaw ~ N(0, sigma), roll/pitch ~ N(0, sigma / 4) (tripods are levelled)."""
    yaw, pitch, roll = np.deg2rad(rng.normal(0.0, [sigma_deg, sigma_deg / 4, sigma_deg / 4]))
    cz, sz, cy, sy, cx, sx = (
        np.cos(yaw),
        np.sin(yaw),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(roll),
        np.sin(roll),
    )
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return rz @ ry @ rx


def rigid_about(
    pts: np.ndarray, centre: np.ndarray, rot: np.ndarray, shift: np.ndarray
) -> np.ndarray:
    """float32 (N, 3) points ``rot @ (p - centre) + centre + shift``.

    Written per component: numpy's matmul of an (N, 3) by a (3, 3) array is many times slower.
    """
    local = [pts[:, i] - np.float32(centre[i]) for i in range(3)]
    out = np.empty_like(pts)
    for k in range(3):
        row = rot[k].astype(np.float32)
        out[:, k] = local[0] * row[0] + local[1] * row[1] + local[2] * row[2]
        out[:, k] += np.float32(centre[k] + shift[k])
    return out
