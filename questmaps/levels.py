"""Storeys of a scan: tilt correction, floor/ceiling heights, and the split of a cloud into levels.

All functions take float32 (N, 3) points in metres (world frame, z up). The cloud is first reduced
to voxels (``voxel_m``), which evens out the scanner's point density; surface normals (the
covariance of the voxels in a cell of 3 voxels a side, wider where the scan is sparse) separate
horizontal surfaces (floors, ceilings, furniture tops) from walls. All of it is sorting and
``np.bincount`` over the voxels: no neighbour search.

* ``correct_tilt``: the mean orientation of near-horizontal normals, refined by a least-squares
  plane through the largest floor band, gives the rotation that makes the floor level.
* ``estimate_levels``: horizontal-surface voxels per height band; bands whose XY footprint is
  large are floor or ceiling candidates. A band is a floor when the walls run *up* from it and a
  ceiling when they run *down* to it. Storeys then follow the floor-ceiling-floor-ceiling...
  order, which also sets furniture tops aside; a level without a ceiling gets
  ``ceiling_z=None`` and a logged warning.
* ``level_scan``: both of the above on one voxelisation (what the map runs).
* ``split_levels``: the point indices of each level, cut halfway between one level's ceiling and
  the next level's floor.
"""

from __future__ import annotations

import inspect
import logging
from dataclasses import dataclass, replace
from itertools import pairwise

import numpy as np

from questmaps.errors import InputError
from questmaps.scene import Level

log = logging.getLogger(__name__)

# A voxel whose normal is within this angle of vertical is part of a horizontal surface; one
# within VERTICAL_DEG of horizontal is part of a wall (or a furniture side).
HORIZONTAL_DEG = 20.0
VERTICAL_DEG = 30.0
# A height band becomes a floor/ceiling candidate with this share of the fullest band's voxels.
CANDIDATE_SHARE = 0.02
# A band up to a slab's thickness above a storey's ceiling, with at least this many wall voxels
# rising from it per wall voxel below it, is the next storey's floor even when the walls below
# win: the storey under it ends inside the wall window below the band.
SLAB_TOP_WALLS = 0.5


@dataclass(frozen=True)
class _Peak:
    z: float  # m, area-weighted mean height of the band
    area: float  # m² of horizontal surface in the band
    walls_above: float  # wall voxels just above the band (count)
    walls_below: float

    @property
    def is_floor(self) -> bool:
        return self.walls_above >= self.walls_below


# Normals come from the voxel centroids inside a cell of NORMAL_CELLS[k] x voxel_m on each side:
# the smallest cell holding at least MIN_NORMAL_VOXELS voxels, so dense scans get local normals
# and sparse ones a wider neighbourhood. Moments per cell are sums over voxels (np.bincount),
# which costs a few passes over the voxels instead of a k-nearest-neighbour search per voxel.
NORMAL_CELLS = (3, 6, 12)
MIN_NORMAL_VOXELS = 6


def _column_bounds(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-column min and max of (N, C): one 1-D pass per column (``a.min(axis=0)`` on a narrow
    array walks it row by row, about ten times slower)."""
    return (np.array([a[:, d].min() for d in range(a.shape[1])]),
            np.array([a[:, d].max() for d in range(a.shape[1])]))


def group_keys(key: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``np.unique(key, return_index=True, return_inverse=True, return_counts=True)`` of int64
    keys: (sorted unique keys, index of each one's first occurrence, each key's position among
    them, counts).

    One ``np.sort`` of key and position packed into one int64 (the key in the high bits) instead
    of ``np.unique``'s argsort, which numpy runs several times slower than a sort (2.3 M voxel
    keys: 0.1 s instead of 0.35 s); keys too large to pack, or negative, go to ``np.unique``.
    """
    key = np.asarray(key, np.int64).reshape(-1)
    n = len(key)
    bits = max(1, (n - 1).bit_length())
    if n == 0 or int(key.min()) < 0 or int(key.max()) >= 1 << (62 - bits):
        uniq, first, inv, count = np.unique(key, return_index=True, return_inverse=True, return_counts=True)
        return uniq, first, inv.reshape(-1), count
    packed = np.sort((key << bits) | np.arange(n, dtype=np.int64))
    order = packed & ((1 << bits) - 1)
    packed >>= bits
    start = np.empty(n, bool)
    start[0] = True
    np.not_equal(packed[1:], packed[:-1], out=start[1:])
    starts = np.flatnonzero(start)
    inv = np.empty(n, np.int64)
    inv[order] = np.cumsum(start) - 1
    return packed[starts], order[starts], inv, np.diff(np.append(starts, n))


def first_indices(key: np.ndarray) -> np.ndarray:
    """``group_keys(key)[1]`` (the index of each distinct key's first occurrence, in key order)
    without the rest, and overwriting ``key`` (an int64 array the caller no longer needs): the
    packed sort is done in place, and no per-key inverse or count is made. On 20 M keys that is
    three fewer 160 MB arrays than :func:`group_keys` allocates."""
    n = len(key)
    bits = max(1, (n - 1).bit_length())
    if n == 0 or key.dtype != np.int64 or int(key.min()) < 0 or int(key.max()) >= 1 << (62 - bits):
        return group_keys(key)[1]
    key <<= bits
    key |= np.arange(n, dtype=np.int64)
    key.sort()
    order = key & ((1 << bits) - 1)
    key >>= bits
    start = np.empty(n, bool)
    start[0] = True
    np.not_equal(key[1:], key[:-1], out=start[1:])
    return order[start]


def _voxelize(points: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Voxel centroids float64 (M, 3) m and integer voxel coordinates int64 (M, 3)."""
    pts = np.asarray(points, np.float32)
    lo, hi = _column_bounds(pts)
    inv_m = np.float32(1.0 / voxel_m)
    dims = ((hi - lo) * inv_m).astype(np.int64) + 1
    key = np.zeros(len(pts), np.int64)
    for d, mult in ((0, dims[1] * dims[2]), (1, dims[2]), (2, 1)):
        col = ((pts[:, d] - lo[d]) * inv_m).astype(np.int64)
        np.clip(col, 0, dims[d] - 1, out=col)
        key += col * mult
    uniq, _, inv, count = group_keys(key)
    cent = np.empty((len(uniq), 3))
    for d in range(3):
        cent[:, d] = np.bincount(inv, weights=pts[:, d], minlength=len(uniq))
    cent /= count[:, None]
    vox_ijk = np.stack([uniq // (dims[1] * dims[2]), (uniq // dims[2]) % dims[1], uniq % dims[2]], -1)
    return cent, vox_ijk


def _smallest_eigenvectors(cov: np.ndarray) -> np.ndarray:
    """Unit eigenvectors (K, 3) of the smallest eigenvalue of symmetric (K, 3, 3) matrices, in
    closed form (trigonometric eigenvalues, then a cross product of two rows of A - lambda I);
    zero where the matrix is isotropic or degenerate (no direction stands out)."""
    a00, a11, a22 = cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2]
    a01, a02, a12 = cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 2]
    q = (a00 + a11 + a22) / 3
    p1 = a01**2 + a02**2 + a12**2
    p = np.sqrt(((a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2 * p1) / 6)
    safe = np.where(p > 0, p, 1.0)
    b00, b11, b22 = (a00 - q) / safe, (a11 - q) / safe, (a22 - q) / safe
    b01, b02, b12 = a01 / safe, a02 / safe, a12 / safe
    det = b00 * (b11 * b22 - b12**2) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)
    phi = np.arccos(np.clip(det / 2, -1.0, 1.0)) / 3
    lam = q + 2 * p * np.cos(phi + 2 * np.pi / 3)
    r0 = np.stack([a00 - lam, a01, a02], -1)
    r1 = np.stack([a01, a11 - lam, a12], -1)
    r2 = np.stack([a02, a12, a22 - lam], -1)
    cands = np.stack([np.cross(r0, r1), np.cross(r0, r2), np.cross(r1, r2)], 1)
    norms = np.linalg.norm(cands, axis=-1)
    best = np.argmax(norms, axis=1)
    vec = cands[np.arange(len(cov)), best]
    n = norms[np.arange(len(cov)), best]
    ok = (n > 1e-12 * np.maximum(q, 1e-30) ** 2) & (p > 0)
    out = np.zeros_like(vec)
    out[ok] = vec[ok] / n[ok, None]
    return out


def _cell_normals(cent: np.ndarray, ijk: np.ndarray, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Per voxel: the unit normal (M, 3) of the voxels in its cell of ``cells`` voxels a side
    (smallest eigenvector of their covariance), and the number of voxels in that cell (M,)."""
    c = ijk // cells
    dims = _column_bounds(c)[1] + 1
    key = (c[:, 0] * dims[1] + c[:, 1]) * dims[2] + c[:, 2]
    _, _, inv, count = group_keys(key)
    k = len(count)
    # centred on the cell's first voxel so the sums of squares keep their precision
    first = np.zeros(k, np.int64)
    first[inv[::-1]] = np.arange(len(inv))[::-1]
    x = cent - cent[first][inv]
    mean = np.stack([np.bincount(inv, weights=x[:, d], minlength=k) for d in range(3)], -1)
    mean /= count[:, None]
    cov = np.empty((k, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            cov[:, a, b] = cov[:, b, a] = (
                np.bincount(inv, weights=x[:, a] * x[:, b], minlength=k) / count
                - mean[:, a] * mean[:, b]
            )
    return _smallest_eigenvectors(cov)[inv], count[inv]


def _voxels_with_normals(points: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Voxel centroids float64 (M, 3) and unit normals float64 (M, 3) (unoriented; all zero
    where no cell of ``NORMAL_CELLS`` holds ``MIN_NORMAL_VOXELS`` voxels: neither floor nor wall)."""
    cent, ijk = _voxelize(points, voxel_m)
    normals = np.zeros_like(cent)
    todo = np.ones(len(cent), bool)
    for cells in NORMAL_CELLS:
        n, count = _cell_normals(cent[todo], ijk[todo], cells)
        ok = count >= MIN_NORMAL_VOXELS
        idx = np.flatnonzero(todo)
        normals[idx[ok]] = n[ok]
        todo[idx[ok]] = False
        if not todo.any():
            break
    return cent, normals


def _check(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must be (N, 3), got {points.shape}")
    if len(points) < 10:
        raise InputError(f"too few points to find levels ({len(points)})")
    return points


def _rotation_to_z(normal: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) that maps unit ``normal`` onto +z.

    Rodrigues' formula about ``normal x z`` (what ``scipy.spatial.transform.Rotation.from_rotvec``
    gives, tested): importing ``scipy.spatial`` for it took 0.2-0.9 s of every bare scan's map.
    """
    n = normal / np.linalg.norm(normal)
    if n[2] < 0:
        n = -n
    axis = np.cross(n, [0.0, 0.0, 1.0])
    s = np.linalg.norm(axis)
    if s < 1e-12:
        return np.eye(3)
    k = axis / s
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    c = n[2]  # cos of the angle between normal and z; s is its sine
    return np.eye(3) + s * kx + (1.0 - c) * (kx @ kx)


def _tilt_rotation(vox: np.ndarray, normals: np.ndarray, *, voxel_m: float, max_tilt_deg: float,
                   min_tilt_deg: float) -> np.ndarray:
    """The levelling rotation (3, 3) from voxel centroids and normals (see ``correct_tilt``);
    the identity when the tilt is below ``min_tilt_deg`` or cannot be measured."""
    cos_lim = np.cos(np.deg2rad(max_tilt_deg + HORIZONTAL_DEG / 2))
    horiz = np.abs(normals[:, 2]) >= cos_lim
    if horiz.sum() < 10:
        log.warning("no horizontal surfaces found; the scan is left as it is")
        return np.eye(3)
    nh = normals[horiz]
    _, vecs = np.linalg.eigh(nh.T @ nh)
    rot = _rotation_to_z(vecs[:, -1])

    # Refine on the strongest band (its voxels only): a plane fit is far more precise than
    # averaged normals, which carry the noise of their cell's fit.
    hv = vox[horiz] @ rot.T
    bin_m = max(voxel_m / 2, 0.01)
    zb = np.floor((hv[:, 2] - hv[:, 2].min()) / bin_m).astype(np.int64)
    counts = np.convolve(np.bincount(zb), np.ones(5), mode="same")
    peak = int(np.argmax(counts))
    band = vox[horiz][np.abs(zb - peak) <= 3]
    if len(band) >= 10:
        centred = band - band.mean(axis=0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        normal = vt[-1]
        if np.degrees(np.arccos(min(1.0, abs(normal[2])))) <= max_tilt_deg + 1:
            rot = _rotation_to_z(normal)

    angle = np.degrees(np.arccos(np.clip(rot[2, 2], -1.0, 1.0)))
    if angle > max_tilt_deg + 1:
        log.warning("estimated tilt %.1f° exceeds %.1f°; the scan is left as it is", angle, max_tilt_deg)
        return np.eye(3)
    if angle < min_tilt_deg:
        return np.eye(3)
    return rot


def correct_tilt(
    points: np.ndarray,
    *,
    voxel_m: float = 0.05,
    max_tilt_deg: float = 10.0,
    min_tilt_deg: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    """Level a scan whose floor is tilted by up to ``max_tilt_deg``.

    points: float32 (N, 3) metres. Returns ``(levelled, rotation)`` with rotation float64 (3, 3)
    and ``levelled = points @ rotation.T`` (float32): a rotation about the world origin, so xy
    moves by about tilt (rad) × |z| + tilt²/2 × |xy| (at 3°: 5 cm per metre of height); rasters
    record the rotation (``Raster.rotation``, ``Raster.levelled_xy``) to map world xy exactly.
    A tilt below ``min_tilt_deg`` is treated as none: the identity and the input itself come back.

    Step 1: the principal axis of the voxel normals that lie within ``max_tilt_deg`` + 10° of z
    (floors, ceilings and table tops; the sign of a normal does not matter). Step 2: in the
    levelled frame, a least-squares plane (SVD) through the voxels of the largest horizontal band
    (the main floor or ceiling) refines the normal.
    """
    points = _check(points)
    vox, normals = _voxels_with_normals(points, voxel_m)
    rot = _tilt_rotation(vox, normals, voxel_m=voxel_m, max_tilt_deg=max_tilt_deg,
                         min_tilt_deg=min_tilt_deg)
    if np.array_equal(rot, np.eye(3)):
        return points, rot
    return (points @ rot.T).astype(np.float32), rot


def _find_peaks(
    vox: np.ndarray,
    normals: np.ndarray,
    *,
    bin_m: float,
    band_m: float,
    cover_cell_m: float,
    wall_window: tuple[float, float],
    min_area_share: float,
    min_area_m2: float,
) -> list[_Peak]:
    """Horizontal bands with a large surface area, lowest first.

    Candidates are the local maxima of the horizontal-voxel count per band; a candidate's area is
    the XY footprint its voxels cover on a ``cover_cell_m`` grid, which hardly depends on how
    densely the scanner sampled it (a floor seen at grazing angles holds few points per m²).
    """
    z = vox[:, 2]
    horiz = np.abs(normals[:, 2]) >= np.cos(np.deg2rad(HORIZONTAL_DEG))
    wall = np.abs(normals[:, 2]) <= np.sin(np.deg2rad(VERTICAL_DEG))
    if not horiz.any():
        return []
    z0 = float(z.min())
    nb = int(np.ceil((float(z.max()) - z0) / bin_m)) + 1
    hz = z[horiz]
    per_bin = np.bincount(((hz - z0) / bin_m).astype(np.int64), minlength=nb).astype(np.float64)
    half = max(1, round(band_m / bin_m))
    profile = np.convolve(per_bin, np.ones(2 * half + 1), mode="same")
    # Candidates: bins holding at least CANDIDATE_SHARE of the fullest band, thinned by
    # non-maximum suppression over two band widths so a noisy floor yields one candidate.
    cand = np.flatnonzero(profile >= CANDIDATE_SHARE * profile.max())
    cand = cand[np.argsort(-profile[cand], kind="stable")]
    taken = np.zeros(nb, bool)
    centres = []
    for b in cand:  # at most a few hundred bins, not a loop over points
        if taken[max(0, b - 2 * half) : b + 2 * half + 1].any():
            continue
        taken[b] = True
        centres.append(int(b))
    cells = np.floor(vox[horiz, :2] / cover_cell_m).astype(np.int64)
    cell_id = (cells[:, 0] - cells[:, 0].min()) * (int(np.ptp(cells[:, 1])) + 1) + (
        cells[:, 1] - cells[:, 1].min()
    )
    bands = []
    for b in sorted(centres):
        sel = np.abs(hz - (z0 + (b + 0.5) * bin_m)) <= (half + 0.5) * bin_m
        area = len(np.unique(cell_id[sel])) * cover_cell_m**2
        bands.append((float(hz[sel].mean()), area))
    if not bands:
        return []
    thresh = max(min_area_m2, min_area_share * max(a for _, a in bands))
    bands = [(zc, a) for zc, a in bands if a >= thresh]
    # Wall voxels inside a kept band are left out: where two bands are close (a thin slab), the
    # other band's edge voxels get mixed normals and would count as walls.
    centre_z = np.array([zc for zc, _ in bands])
    wz = np.sort(z[wall])
    if len(wz):
        near_band = np.abs(wz[:, None] - centre_z[None, :]).min(axis=1) <= (half + 1) * bin_m
        wz = wz[~near_band]
    lo_w, hi_w = wall_window
    peaks = []
    for zc, area in bands:
        above = np.searchsorted(wz, zc + hi_w) - np.searchsorted(wz, zc + lo_w)
        below = np.searchsorted(wz, zc - lo_w) - np.searchsorted(wz, zc - hi_w)
        peaks.append(_Peak(zc, area, float(above), float(below)))
    return peaks


def _main_floor(peaks: list[_Peak], i: int, merge_m: float) -> _Peak:
    """The largest floor band from ``peaks[i]`` up to ``merge_m`` above it: a storey's floor
    among a sunken area, a raised platform or stray returns just below the floor."""
    near = [p for p in peaks[i:] if p.is_floor and p.z - peaks[i].z <= merge_m]
    return max(near, key=lambda p: p.area)


def _storeys(
    peaks: list[_Peak],
    *,
    strong_area: float,
    min_level_height: float,
    max_slab_m: float,
    floor_merge_m: float,
) -> list[tuple[_Peak, _Peak | None]]:
    """(floor, ceiling or None) per storey, from the bands lowest first.

    A storey starts at a floor band; its ceiling is the highest strong ceiling band at least
    ``min_level_height`` above that floor; the next storey starts at the first floor band above
    that ceiling. Without a ceiling, a floor band at least ``min_level_height`` higher starts the
    next storey, unless a strong ceiling lies less than a storey above it (then it is furniture
    under that ceiling, e.g. wardrobe tops). Each storey floor is the largest floor band within
    ``floor_merge_m`` above the band that starts it.
    """
    ceilings = [p for p in peaks if not p.is_floor and p.area >= strong_area]
    out: list[tuple[_Peak, _Peak | None]] = []
    floor: _Peak | None = None
    ceiling: _Peak | None = None
    for i, p in enumerate(peaks):
        if not p.is_floor:
            if (floor is not None and ceiling is not None and 0 < p.z - ceiling.z <= max_slab_m
                    and p.walls_above >= SLAB_TOP_WALLS * p.walls_below
                    and any(c.z - p.z >= min_level_height for c in ceilings)):
                # the top face of the slab over this storey's ceiling: the lower storey's walls
                # end within the wall window below it and outnumber the walls rising from it
                out.append((floor, ceiling))
                near = [p, *(q for q in peaks[i + 1:] if q.is_floor and q.z - p.z <= floor_merge_m)]
                floor, ceiling = max(near, key=lambda q: q.area), None
                continue
            if floor is not None and p in ceilings and p.z - floor.z >= min_level_height:
                ceiling = p if ceiling is None or p.z > ceiling.z else ceiling
            continue
        if floor is None:
            floor = _main_floor(peaks, i, floor_merge_m)
        elif ceiling is not None:
            if p.z > ceiling.z:  # the first floor above this storey's ceiling
                out.append((floor, ceiling))
                floor, ceiling = _main_floor(peaks, i, floor_merge_m), None
        elif p.z - floor.z >= min_level_height:
            nxt = peaks[i + 1] if i + 1 < len(peaks) else None
            if p.area >= strong_area and nxt is not None and nxt.is_floor and nxt.z - p.z <= max_slab_m:
                ceiling = p  # the underside of a thin slab, with too little wall evidence
                continue
            above = next((c for c in ceilings if c.z > p.z), None)
            if above is not None and above.z - p.z < min_level_height:
                continue
            out.append((floor, None))
            floor = _main_floor(peaks, i, floor_merge_m)
    if floor is not None:
        out.append((floor, ceiling))
    return out


def estimate_levels(
    points: np.ndarray,
    *,
    bin_m: float = 0.02,
    min_level_height: float = 1.8,
    voxel_m: float = 0.05,
    band_m: float = 0.04,
    min_floor_share: float = 0.05,
    min_ceiling_share: float = 0.3,
    min_area_m2: float = 1.0,
    cover_cell_m: float = 0.25,
    wall_window: tuple[float, float] = (0.08, 0.4),
    max_slab_m: float = 0.6,
    floor_merge_m: float = 0.3,
    max_points: int = 1_000_000,
) -> list[Level]:
    """Floor and ceiling heights of every storey, lowest first.

    points: float32 (N, 3) metres of a levelled scan (see ``correct_tilt``; a tilt of about a
        degree is tolerated as it is).
    bin_m: height histogram bin (m). band_m: half-width (m) of the band summed around a bin,
        which absorbs scan noise. min_level_height: the least floor-to-ceiling (and
        floor-to-next-floor) distance (m) of a storey.
    min_floor_share / min_ceiling_share / min_area_m2: a floor band covers at least
        ``min_floor_share`` of the largest band's area, a ceiling band ``min_ceiling_share``, and
        both at least ``min_area_m2``. Areas are XY footprints on a ``cover_cell_m`` grid, so a
        sparsely scanned floor counts in full; floors still come out smaller than ceilings
        (furniture hides them, tripod scanners see them at grazing angles), hence the lower share.
        Furniture tops can pass the floor share; the storey logic sets them aside.
    wall_window: (near, far) distances (m) above and below a band where wall voxels are counted to
        tell a floor (walls rise from it) from a ceiling (walls hang down to it); the near end
        skips the band itself, and the far end stays inside a floor slab's thickness scale so a
        ceiling is not mistaken for the floor above it.
    max_slab_m: a floor band this close above another band that is itself a storey above the
        current floor makes the lower one a ceiling (the two faces of a slab), whatever the walls
        say; thin slabs leave too little wall evidence.
    floor_merge_m: floor bands this close above a storey's first floor band belong to that floor
        (sunken areas, platforms, stray returns below the floor): the largest is the floor.
    max_points: larger clouds are subsampled with a fixed stride (deterministic).

    Returns ``Level(index, floor_z, ceiling_z)``; ``ceiling_z`` is None (with a logged warning)
    for a storey whose scan shows no ceiling. Raises ``InputError`` when no floor is found.
    """
    points = _check(points)
    if len(points) > max_points:
        points = points[:: int(np.ceil(len(points) / max_points))]
    vox, normals = _voxels_with_normals(points, voxel_m)
    return _levels_from_voxels(
        vox, normals, bin_m=bin_m, min_level_height=min_level_height, band_m=band_m,
        min_floor_share=min_floor_share, min_ceiling_share=min_ceiling_share,
        min_area_m2=min_area_m2, cover_cell_m=cover_cell_m, wall_window=wall_window,
        max_slab_m=max_slab_m, floor_merge_m=floor_merge_m,
    )


def _levels_from_voxels(
    vox: np.ndarray, normals: np.ndarray, *, bin_m: float, min_level_height: float, band_m: float,
    min_floor_share: float, min_ceiling_share: float, min_area_m2: float, cover_cell_m: float,
    wall_window: tuple[float, float], max_slab_m: float, floor_merge_m: float,
) -> list[Level]:
    """``estimate_levels`` on voxel centroids and normals (levelled frame)."""
    peaks = _find_peaks(
        vox, normals, bin_m=bin_m, band_m=band_m, cover_cell_m=cover_cell_m,
        wall_window=wall_window, min_area_share=min_floor_share, min_area_m2=min_area_m2,
    )
    # A band above the lowest one without a single wall voxel near it (a scan of slabs only, no
    # walls) cannot be told from a floor by the walls; a storey's floor has walls rising from it,
    # so such a band is taken as a ceiling.
    peaks = [
        replace(p, walls_below=0.5) if k and p.walls_above == p.walls_below == 0 else p
        for k, p in enumerate(peaks)
    ]
    if not any(p.is_floor for p in peaks):
        raise InputError("no floor found: the scan has no large horizontal surface with walls above it")
    strong = max(min_area_m2, min_ceiling_share * max(p.area for p in peaks))
    levels = []
    for k, (f, c) in enumerate(
        _storeys(
            peaks, strong_area=strong, min_level_height=min_level_height, max_slab_m=max_slab_m,
            floor_merge_m=floor_merge_m,
        )
    ):
        if c is None:
            log.warning(
                "level %d (floor %.2f m): no ceiling found in the scan; its height is unknown", k, f.z
            )
        levels.append(Level(k, round(f.z, 4), None if c is None else round(c.z, 4)))
    return levels


def level_scan(
    points: np.ndarray, *, level_tilt: bool = True, voxel_m: float = 0.05,
    max_points: int = 1_000_000,
) -> tuple[np.ndarray, np.ndarray, list[Level]]:
    """``correct_tilt`` then ``estimate_levels`` with one voxelisation: ``(levelled, rotation,
    levels)`` with the defaults of both.

    points: float32 (N, 3) metres. The voxels (of a stride subsample of at most ``max_points``
    points) and their normals are computed once; when the scan is tilted they are turned with it
    instead of being recomputed. level_tilt: False keeps the scan as it is (rotation identity).
    Raises ``InputError`` when no floor is found.
    """
    points = _check(points)
    sub = points[:: int(np.ceil(len(points) / max_points))] if len(points) > max_points else points
    vox, normals = _voxels_with_normals(sub, voxel_m)
    rot = np.eye(3)
    if level_tilt:
        rot = _tilt_rotation(vox, normals, voxel_m=voxel_m, max_tilt_deg=10.0, min_tilt_deg=0.1)
    if not np.array_equal(rot, np.eye(3)):
        points = (points @ rot.T).astype(np.float32)
        vox, normals = vox @ rot.T, normals @ rot.T
    defaults = {k: v.default for k, v in inspect.signature(estimate_levels).parameters.items()
                if k not in ("points", "voxel_m", "max_points")}
    return points, rot, _levels_from_voxels(vox, normals, **defaults)


def split_levels(points: np.ndarray, levels: list[Level], *, margin_m: float = 0.1) -> list[np.ndarray]:
    """Indices (int64 (n_k,)) of the points of each level, in the order of ``levels``.

    points: float (N, 3) metres in the frame the levels were estimated in. Level k spans from the
    cut below it to the cut above it; a cut lies halfway between level k's ceiling and level
    k+1's floor, or ``margin_m`` below level k+1's floor when level k has no ceiling. The lowest
    level reaches down to -inf and the highest up to +inf, so every point belongs to one level.
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must be (N, 3), got {points.shape}")
    if not levels:
        raise InputError("no levels to split the points into")
    order = sorted(range(len(levels)), key=lambda i: levels[i].floor_z)
    cuts = []
    for a, b in pairwise(order):
        lo, hi = levels[a], levels[b]
        cuts.append(
            (lo.ceiling_z + hi.floor_z) / 2 if lo.ceiling_z is not None and lo.ceiling_z < hi.floor_z
            else hi.floor_z - margin_m
        )
    which = np.searchsorted(np.asarray(cuts, np.float64), points[:, 2], side="right")
    out: list[np.ndarray] = [np.zeros(0, np.int64)] * len(levels)
    sorted_idx = np.argsort(which, kind="stable")
    bounds = np.searchsorted(which[sorted_idx], np.arange(len(levels) + 1))
    for rank, i in enumerate(order):
        out[i] = sorted_idx[bounds[rank] : bounds[rank + 1]].astype(np.int64)
    return out
