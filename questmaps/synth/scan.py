"""Simulated tripod laser scans of a ``House`` by ray casting (open3d ``RaycastingScene``).

Each scanner casts a panorama: a regular azimuth x elevation grid over the full sphere minus a
cone below the tripod, with a random heading per station. Regular angular sampling makes point
density fall with the square of the distance and leaves occlusion shadows behind furniture and
door jambs, as in real terrestrial scans. On top come the effects that make real scans hard:

- range noise along the ray (growing with range) plus a small isotropic jitter;
- outliers: stray returns at a wrong range along the ray, a few floating points, and "mixed
  pixels" interpolated between the two surfaces at depth edges;
- glass: most rays pass through windows;
- ceiling holes: discs of the ceiling give no return (rays go through to what lies above);
- unscanned rooms: their scanners are skipped, so they only get what neighbours see through doors;
- registration error: each station's points carry a small rigid misalignment.

Everything is vectorised over all rays of all stations; the scene is built once per house.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from questmaps.errors import InputError
from questmaps.o3d import o3d
from questmaps.synth.colors import RoomLookup, shade_points, surface_palette
from questmaps.synth.house import SURFACE_CLASSES, House
from questmaps.synth.scan_effects import (
    draw_ceiling_holes,
    in_discs,
    mix_depth_edges,
    noisy_points,
    rigid_about,
    small_rotation,
)

_EPS_THROUGH = 1e-3  # m, a ray passing a transparent surface restarts this far beyond it
_MAX_PASSES = 4  # transparent surfaces a single ray may pass (window, hole, double glazing...)
_ROOM_PROBE = 0.08  # m, step back toward the scanner to find the room a wall face belongs to


@dataclass(frozen=True)
class ScanResult:
    """A simulated scan with per-point bookkeeping (world frame, metres).

    points: float32 (N, 3); colors: uint8 (N, 3) RGB.
    scanner: int16 (N,) index into ``House.scanner_positions`` of the station that saw each point.
    triangle: int64 (N,) mesh triangle whose surface produced the point.
    is_outlier: bool (N,) stray returns, floating points and mixed pixels (not on a surface).
    """

    points: np.ndarray
    colors: np.ndarray
    scanner: np.ndarray
    triangle: np.ndarray
    is_outlier: np.ndarray


def _check_house(house: House) -> None:
    v, t = np.asarray(house.vertices), np.asarray(house.triangles)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"house vertices must be (V, 3), got {v.shape}")
    if t.ndim != 2 or t.shape[1] != 3:
        raise InputError(f"house triangles must be (T, 3), got {t.shape}")
    if len(t) and (t.min() < 0 or t.max() >= len(v)):
        raise InputError(f"house triangles index vertices outside [0, {len(v)})")
    for name in ("triangle_class", "triangle_room"):
        if len(getattr(house, name)) != len(t):
            raise InputError(
                f"house {name} has {len(getattr(house, name))} entries for {len(t)} triangles"
            )
    s = np.asarray(house.scanner_positions)
    if s.ndim != 2 or s.shape[1] != 3 or len(house.scanner_rooms) != len(s):
        raise InputError("house scanner_positions must be (S, 3) with one scanner_rooms entry each")
    if len(s) == 0:
        raise InputError("house has no scanner positions")


def panorama_grid(n_rays: int, *, tripod_cone_deg: float) -> tuple[int, int, float]:
    """Rows, columns and angular step (rad) of a panorama with about ``n_rays`` rays.

    The grid spans azimuth [0, 2 pi) and elevation [-90 deg + tripod_cone_deg, +90 deg] with the
    same step on both axes, like a tripod scanner's mirror and turntable.
    """
    span = np.pi - np.deg2rad(tripod_cone_deg)
    step = float(np.sqrt(2.0 * np.pi * span / max(n_rays, 1)))
    return max(4, round(span / step)), max(8, round(2.0 * np.pi / step)), step


def _panorama_directions(
    n_el: int, n_az: int, step: float, cone: float, rng: np.random.Generator
) -> np.ndarray:
    """float32 (n_el, n_az, 3) unit ray directions of one station (random heading, tiny jitter)."""
    el = -0.5 * np.pi + cone + (np.arange(n_el) + 0.5) * ((np.pi - cone) / n_el)
    az = rng.uniform(0.0, 2.0 * np.pi) + np.arange(n_az) * (2.0 * np.pi / n_az)
    el = el + rng.normal(0.0, 0.05 * step, n_el)  # encoder jitter, per row / column
    az = az + rng.normal(0.0, 0.05 * step, n_az)
    ce, se = np.cos(el)[:, None], np.sin(el)[:, None]
    out = np.empty((n_el, n_az, 3), np.float32)
    out[..., 0] = ce * np.cos(az)[None, :]
    out[..., 1] = ce * np.sin(az)[None, :]
    out[..., 2] = se
    return out


def _cast_from(
    scene, origin: np.ndarray, dirs: np.ndarray, threads: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cast rays from one origin (3,) along float32 (M, 3) ``dirs``.

    Returns distances float32 (M,) (inf = miss), triangle ids int64 (M,) (-1 = miss) and unit
    normals float32 (M, 3) of the hit triangles.
    """
    rays = np.empty((len(dirs), 6), np.float32)
    rays[:, :3] = origin
    rays[:, 3:] = dirs
    return _cast(scene, rays, threads)


def _cast(scene, rays: np.ndarray, threads: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    res = scene.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=threads)
    t = res["t_hit"].numpy()
    prim = res["primitive_ids"].numpy().astype(np.int64)
    prim[~np.isfinite(t)] = -1
    return t, prim, res["primitive_normals"].numpy()


@dataclass(frozen=True)
class _Transparency:
    """Which hits a ray passes through: window glass (at random) and ceiling inside hole discs."""

    is_window: np.ndarray  # bool (T,)
    is_ceiling: np.ndarray  # bool (T,)
    discs: np.ndarray  # float64 (K, 4) x, y, z, radius
    window_return_share: float


def _pass_transparent(
    scene,
    origin: np.ndarray,
    dirs: np.ndarray,
    t: np.ndarray,
    prim: np.ndarray,
    normals: np.ndarray,
    rule: _Transparency,
    rng: np.random.Generator,
    threads: int,
) -> None:
    """Re-cast rays that hit a transparent surface from just beyond it (in place)."""
    offset = np.zeros(len(t), np.float32)
    see_through = rule.is_window | rule.is_ceiling if len(rule.discs) else rule.is_window
    if not see_through.any():
        return
    settled = np.zeros(len(t), bool)  # rays whose current hit returned (glass reflects once)
    for _ in range(_MAX_PASSES):
        cand = np.flatnonzero(see_through[prim] & (prim >= 0) & ~settled)
        if len(cand) == 0:
            break
        p = origin + dirs[cand] * (offset[cand] + t[cand])[:, None]
        win = rule.is_window[prim[cand]]
        through = np.zeros(len(cand), bool)
        through[win] = rng.random(int(win.sum())) >= rule.window_return_share
        if len(rule.discs):
            through[~win] = in_discs(p[~win], rule.discs)
        settled[cand[~through]] = True
        sel = cand[through]
        if len(sel) == 0:
            break
        restart = np.empty((len(sel), 6), np.float32)
        restart[:, 3:] = dirs[sel]
        restart[:, :3] = p[through] + dirs[sel] * _EPS_THROUGH
        t2, prim2, n2 = _cast(scene, restart, threads)
        offset[sel] += t[sel] + _EPS_THROUGH
        t[sel], prim[sel], normals[sel] = t2, prim2, n2
    t += offset  # inf stays inf


def scan_house_detailed(
    house: House,
    *,
    rng: np.random.Generator,
    points_target: int = 2_000_000,
    noise_sigma: float = 0.005,
    outlier_share: float = 0.002,
    mixed_pixel_share: float = 0.3,
    unscanned_rooms: tuple[int, ...] = (),
    ceiling_holes: int = 0,
    ceiling_hole_discs: np.ndarray | None = None,
    ceiling_hole_radius: tuple[float, float] = (0.3, 1.2),
    registration_sigma_m: float = 0.0,
    registration_sigma_deg: float = 0.0,
    window_return_share: float = 0.2,
    max_range: float = 20.0,
    min_range: float = 0.2,
    tripod_cone_deg: float = 35.0,
    threads: int = 0,
) -> ScanResult:
    """Scan ``house`` from its scanner positions; see ``scan_house`` for the arguments."""
    _check_house(house)
    if points_target < 1:
        raise InputError(f"points_target must be >= 1, got {points_target}")
    if noise_sigma < 0 or not 0 <= outlier_share <= 1 or not 0 <= mixed_pixel_share <= 1:
        raise InputError("noise_sigma must be >= 0; outlier_share and mixed_pixel_share in [0, 1]")
    if not 0 <= tripod_cone_deg < 180:
        raise InputError(f"tripod_cone_deg must be in [0, 180), got {tripod_cone_deg}")
    active = np.flatnonzero(~np.isin(house.scanner_rooms, np.asarray(unscanned_rooms, np.int64)))
    if len(active) == 0:
        raise InputError(f"every scanner stands in an unscanned room {tuple(unscanned_rooms)}")
    if ceiling_hole_discs is None:
        ceiling_hole_discs = draw_ceiling_holes(
            house, rng=rng, count=ceiling_holes, radius_range=ceiling_hole_radius
        )
    discs = np.asarray(ceiling_hole_discs, np.float64).reshape(-1, 4)

    cls = np.asarray(house.triangle_class, np.uint8)
    scene = o3d.t.geometry.RaycastingScene(nthreads=threads)
    if len(house.triangles):
        scene.add_triangles(
            o3d.core.Tensor(np.ascontiguousarray(house.vertices, np.float32)),
            o3d.core.Tensor(np.ascontiguousarray(house.triangles, np.uint32)),
        )
    palette = surface_palette(house, rng=rng)
    lookup = RoomLookup(house)
    transparent = _Transparency(
        is_window=cls == SURFACE_CLASSES["window"],
        is_ceiling=cls == SURFACE_CLASSES["ceiling"],
        discs=discs,
        window_return_share=window_return_share,
    )
    box = (
        (np.min(house.vertices, axis=0), np.max(house.vertices, axis=0))
        if len(house.vertices)
        else (np.zeros(3), np.zeros(3))
    )
    n_el, n_az, step = panorama_grid(points_target // len(active), tripod_cone_deg=tripod_cone_deg)
    cone = np.deg2rad(tripod_cone_deg)

    # Station by station: each block of points has one origin, exposure and registration error,
    # and the arrays stay small enough to be cache friendly.
    parts: list[tuple[np.ndarray, ...]] = []
    for k in active:
        origin = np.asarray(house.scanner_positions[k], np.float32)
        dirs = _panorama_directions(n_el, n_az, step, cone, rng).reshape(-1, 3)
        t, prim, normals = _cast_from(scene, origin, dirs, threads)
        _pass_transparent(scene, origin, dirs, t, prim, normals, transparent, rng, threads)
        mixed = mix_depth_edges(t.reshape(n_el, n_az), mixed_pixel_share, rng).reshape(-1)
        keep = np.flatnonzero(np.isfinite(t) & (t >= min_range) & (t <= max_range))
        d, r, tri = dirs[keep], t[keep], prim[keep]
        pts, outlier = noisy_points(
            origin, d, r, noise_sigma=noise_sigma, outlier_share=outlier_share, box=box, rng=rng
        )
        outlier |= mixed[keep]
        if registration_sigma_m > 0 or registration_sigma_deg > 0:
            rot = small_rotation(rng, registration_sigma_deg)
            shift = rng.normal(0.0, registration_sigma_m, 3) * np.array([1.0, 1.0, 1.0 / 3.0])
            pts = rigid_about(pts, origin, rot, shift)
        # Colour: the surface's colour (walls take the colour of the room on the scanner's side),
        # shaded by incidence, with this station's exposure and white balance.
        base = palette.triangle_rgb[tri]
        by_room = np.flatnonzero(palette.needs_room[tri])
        if len(by_room):
            probe = origin + d[by_room] * (r[by_room] - _ROOM_PROBE)[:, None]
            room = lookup.room_index(probe)
            room[room < 0] = lookup.n_rooms
            base[by_room] = palette.class_room_rgb[cls[tri[by_room]], room]
        cos_inc = np.abs(np.einsum("ij,ij->i", d, normals[keep]))
        exposure = (rng.uniform(0.85, 1.15) * rng.normal(1.0, 0.03, 3)).astype(np.float32)
        colors = shade_points(base, cos_inc, exposure, rng=rng)
        parts.append((pts, colors, np.full(len(keep), k, np.int16), tri, outlier))

    return ScanResult(*(np.concatenate(col) for col in zip(*parts)))


def scan_house(
    house: House,
    *,
    rng: np.random.Generator,
    points_target: int = 2_000_000,
    noise_sigma: float = 0.005,
    outlier_share: float = 0.002,
    mixed_pixel_share: float = 0.3,
    unscanned_rooms: tuple[int, ...] = (),
    ceiling_holes: int = 0,
    ceiling_hole_discs: np.ndarray | None = None,
    ceiling_hole_radius: tuple[float, float] = (0.3, 1.2),
    registration_sigma_m: float = 0.0,
    registration_sigma_deg: float = 0.0,
    window_return_share: float = 0.2,
    max_range: float = 20.0,
    min_range: float = 0.2,
    tripod_cone_deg: float = 35.0,
    threads: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Simulate a multi-station tripod scan of ``house``. Deterministic for a given ``rng`` state.

    Args:
        house: the mesh, surface classes and scanner positions (world frame, metres).
        rng: the only source of randomness.
        points_target: total rays cast (before misses), shared evenly by the active stations; a
            closed house returns about this many points.
        noise_sigma: range noise std (m) at 0 m range, growing by 10 % per metre; an isotropic
            jitter of a quarter of it is added too.
        outlier_share: share of points returned at a wrong range along their ray (a fifth of
            them float anywhere in the house's bounding box).
        mixed_pixel_share: share of depth-edge pixels (range jump > 0.15 m) turned into mixed
            pixels between the two surfaces.
        unscanned_rooms: room_ids whose scanners are skipped.
        ceiling_holes: number of random ceiling holes (used when ``ceiling_hole_discs`` is None).
        ceiling_hole_discs: explicit (K, 4) discs (x, y, z, radius; m) of ceiling with no return.
        ceiling_hole_radius: radius range (m) of random holes.
        registration_sigma_m / registration_sigma_deg: std of each station's rigid misalignment
            (translation in m, z at a third; yaw in degrees, roll and pitch at a quarter).
        window_return_share: share of rays that window glass returns; the rest pass through.
        max_range / min_range: accepted hit distances (m).
        tripod_cone_deg: the cone below the scanner (from straight down) with no rays.
        threads: threads for open3d (0 = all cores).

    Returns:
        points float32 (N, 3) world metres and colors uint8 (N, 3) RGB, grouped by station.

    Raises:
        InputError: malformed house (shapes, indices), no scanner, every scanner unscanned, or
            out-of-range arguments.
    """
    res = scan_house_detailed(
        house,
        rng=rng,
        points_target=points_target,
        noise_sigma=noise_sigma,
        outlier_share=outlier_share,
        mixed_pixel_share=mixed_pixel_share,
        unscanned_rooms=unscanned_rooms,
        ceiling_holes=ceiling_holes,
        ceiling_hole_discs=ceiling_hole_discs,
        ceiling_hole_radius=ceiling_hole_radius,
        registration_sigma_m=registration_sigma_m,
        registration_sigma_deg=registration_sigma_deg,
        window_return_share=window_return_share,
        max_range=max_range,
        min_range=min_range,
        tripod_cone_deg=tripod_cone_deg,
        threads=threads,
    )
    return res.points, res.colors
