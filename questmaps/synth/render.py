"""Posed RGB-D frames of a generated house, ray cast with open3d along a walk through every room.

Each frame is a pinhole camera (OpenCV convention) on the walk of ``questmaps.synth.walk``; all
pixels of a batch of frames are cast in one ``RaycastingScene.cast_rays`` call. A frame has:

- colour: the surface colours of the scanner simulation (``questmaps.synth.colors``: walls take
  the paint of the room they face, furniture its object's colour), shaded by incidence, with a
  per-frame exposure and white balance;
- depth along the optical axis, with noise growing with the square of the depth (as structured
  light and stereo sensors), no depth beyond ``max_depth_m``, on window glass and at misses, and a
  ``missing_depth_share`` of pixels dropped (grazing surfaces first);
- instance ids: ``object_id + 1`` of the house's objects (0 for walls, floors, ceilings, doors);
- the walk: a look round each room, then a few views of each object (``views_per_object``);
- the pose a tracker would report: the true pose with a drift that grows as a random walk with
  the distance walked (``pose_drift_m``, ``pose_drift_deg`` per metre, about the camera).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import shapely
from rich.progress import track

from questmaps.config import RenderConfig
from questmaps.errors import InputError
from questmaps.io.frames import Frame, intrinsics_matrix, write_frames
from questmaps.o3d import o3d
from questmaps.scene import Scene
from questmaps.synth.colors import RoomLookup, shade_points, surface_palette
from questmaps.synth.house import SURFACE_CLASSES, House
from questmaps.synth.scan import _check_house
from questmaps.synth.scan_effects import small_rotation
from questmaps.synth.walk import CameraPose, camera_to_world, plan_walk

_ROOM_PROBE = 0.08  # m, step back toward the camera to find the room a wall face belongs to
_SKY_RGB = np.array([205, 212, 222], np.uint8)  # what a ray leaving the house sees
_BATCH = 8  # frames per cast_rays call
_MAX_EDGE_M = 2.0  # longer mesh triangles are split before ray casting


_D = RenderConfig()


def camera_matrix(width: int, height: int, fov_deg: float) -> np.ndarray:
    """float64 (3, 3) pinhole intrinsics of a ``width`` x ``height`` camera with horizontal
    field of view ``fov_deg``, square pixels, principal point at the image centre."""
    if width < 1 or height < 1:
        raise InputError(f"image size must be positive, got {width}x{height}")
    if not 1.0 <= fov_deg <= 170.0:
        raise InputError(f"fov_deg must be in [1, 170], got {fov_deg}")
    f = 0.5 * width / np.tan(np.deg2rad(fov_deg) / 2.0)
    return intrinsics_matrix(f, f, (width - 1) / 2.0, (height - 1) / 2.0)


def triangle_instances(house: House) -> np.ndarray:
    """uint16 (T,) instance id of each triangle: object_id + 1 of the object box it is a face of
    (furniture and stairs), 0 for everything else.

    A triangle belongs to the box that holds all three of its corners (2 cm slack), the tightest
    one where several do. Its centroid alone would not do: where a small box sits partly inside a
    larger one (a cushion sunk into a sofa), the centroid of a large face of the larger box often
    lies inside the small box, and that whole face would be labelled with the small object.
    """
    cls = np.asarray(house.triangle_class)
    out = np.zeros(len(cls), np.uint16)
    cand = np.flatnonzero((cls == SURFACE_CLASSES["furniture"]) | (cls == SURFACE_CLASSES["stairs"]))
    if len(cand) == 0 or not house.objects:
        return out
    corners = np.asarray(house.vertices, np.float64)[np.asarray(house.triangles)[cand]]  # (k, 3, 3)
    owner = np.full(len(cand), -1, np.int64)
    best = np.full(len(cand), np.inf)
    for k, ob in enumerate(house.objects):
        local = (corners - np.asarray(ob.center, np.float64)) @ np.asarray(ob.rotation, np.float64)
        excess = np.max(np.abs(local) - np.asarray(ob.half_extents, np.float64), axis=(1, 2))
        size = float(np.prod(ob.half_extents))
        hit = (excess <= 0.02) & (size < best)
        owner[hit], best[hit] = k, size
    ids = np.array([o.object_id for o in house.objects], np.int64)
    hit = owner >= 0
    out[cand[hit]] = (ids[owner[hit]] + 1).astype(np.uint16)
    return out


def door_leaf_footprints(house: House) -> shapely.Geometry:
    """The XY footprints (world m) of the house's door leaves, as one geometry."""
    sel = np.flatnonzero(np.asarray(house.triangle_class) == SURFACE_CLASSES["door_leaf"])
    if len(sel) == 0:
        return shapely.GeometryCollection()
    corners = np.asarray(house.vertices, np.float64)[np.asarray(house.triangles)[sel]][:, :, :2]
    hulls = shapely.convex_hull(shapely.multipoints(corners))  # lines for vertical faces
    return shapely.union_all(shapely.buffer(hulls, 0.01))


def drifted_poses(
    true_poses: np.ndarray, walked_m: np.ndarray, *, drift_m: float, drift_deg: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """float64 (F, 4, 4) the poses a tracker reports for the true (F, 4, 4) camera-to-world poses.

    The error is a random walk started at the first frame (no error): at frame k, after
    ``walked_m[k]`` metres, a rigid increment with translation std ``drift_m * sqrt(walked)`` per
    axis (z at a third) and rotation std ``drift_deg * sqrt(walked)`` about the current camera
    centre (yaw; roll and pitch at a quarter) joins the accumulated error.
    """
    out = np.array(true_poses, np.float64, copy=True)
    if drift_m < 0 or drift_deg < 0:
        raise InputError(f"pose drift must be >= 0, got {drift_m} m, {drift_deg} deg")
    err = np.eye(4)
    for k in range(len(out)):  # a random walk is sequential; one step per frame, not per pixel
        scale = np.sqrt(max(float(walked_m[k]), 0.0)) if k else 0.0
        if scale > 0 and (drift_m > 0 or drift_deg > 0):
            centre = err[:3, :3] @ out[k, :3, 3] + err[:3, 3]
            rot = small_rotation(rng, drift_deg * scale)
            step = np.eye(4)
            step[:3, :3] = rot
            step[:3, 3] = centre - rot @ centre + rng.normal(0.0, drift_m * scale, 3) * [1, 1, 1 / 3]
            err = step @ err
        out[k] = err @ out[k]
    return out


def split_long_triangles(corners: np.ndarray, max_edge: float) -> tuple[np.ndarray, np.ndarray]:
    """Midpoint-split float64 (T, 3, 3) triangles until no edge exceeds ``max_edge`` (m).

    Long slivers (walls, floors) make loose bounding-volume boxes; split, the same house casts
    about twice as fast. Returns the (T', 3, 3) triangles and int64 (T',) the index of the
    input triangle each came from.
    """
    parent = np.arange(len(corners), dtype=np.int64)
    for _ in range(12):  # each pass halves the longest edges
        if len(corners) == 0:
            break
        edge = np.linalg.norm(corners[:, [1, 2, 0]] - corners, axis=2).max(axis=1)
        big = edge > max_edge
        if not big.any():
            break
        a, b, c = corners[big, 0], corners[big, 1], corners[big, 2]
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        kids = np.stack([np.stack(k, axis=1) for k in ((a, ab, ca), (ab, b, bc), (ca, bc, c),
                                                       (ab, bc, ca))], axis=1).reshape(-1, 3, 3)
        corners = np.concatenate([corners[~big], kids])
        parent = np.concatenate([parent[~big], np.repeat(parent[big], 4)])
    return corners, parent


def _pixel_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """float32 (H*W, 3) camera-frame ray directions with z = 1 (so a hit's t is its depth)."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    return d.reshape(-1, 3).astype(np.float32)


class _HouseRenderer:
    """The ray-casting scene, colours and instance ids of one house, built once."""

    def __init__(self, house: House, *, rng: np.random.Generator, threads: int) -> None:
        _check_house(house)
        self.scene = o3d.t.geometry.RaycastingScene(nthreads=threads)
        corners, self.parent = split_long_triangles(
            np.asarray(house.vertices, np.float64)[np.asarray(house.triangles)], _MAX_EDGE_M)
        if len(corners):
            self.scene.add_triangles(
                o3d.core.Tensor(np.ascontiguousarray(corners.reshape(-1, 3), np.float32)),
                o3d.core.Tensor(np.arange(corners.size // 3, dtype=np.uint32).reshape(-1, 3)),
            )
        self.threads = threads
        self.cls = np.asarray(house.triangle_class, np.uint8)
        self.palette = surface_palette(house, rng=rng)
        self.lookup = RoomLookup(house)
        self.instances = triangle_instances(house)
        self.is_window = self.cls == SURFACE_CLASSES["window"]

    def cast(self, rays: np.ndarray, inv_norm: np.ndarray):
        """Per ray (M,): depth t (inf = miss), triangle id (-1 = miss), |cos incidence|.

        rays: float32 (M, 6) origin and direction; inv_norm: float32 (M,) 1 / |direction|."""
        dirs = rays[:, 3:]
        res = self.scene.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=self.threads)
        t = res["t_hit"].numpy()
        hit = np.isfinite(t)
        prim = np.where(hit, self.parent[np.where(hit, res["primitive_ids"].numpy(), 0)], -1)
        n = res["primitive_normals"].numpy()
        cos = n[:, 0] * dirs[:, 0]
        cos += n[:, 1] * dirs[:, 1]
        cos += n[:, 2] * dirs[:, 2]
        np.abs(cos, out=cos)
        cos *= inv_norm
        cos[~hit] = 1.0
        return t, prim, cos

    def colours(self, origin, dirs, inv_norm, t, prim, cos, exposure, rng) -> np.ndarray:
        """uint8 (M, 3) colours of one frame's rays from one camera centre ``origin`` (3,)."""
        hit = prim >= 0
        tri = np.where(hit, prim, 0)
        base = self.palette.triangle_rgb[tri]
        by_room = np.flatnonzero(hit & self.palette.needs_room[tri])
        if len(by_room):
            back = t[by_room] - _ROOM_PROBE * inv_norm[by_room]
            probe = origin + dirs[by_room] * back[:, None]
            room = self.lookup.room_index(probe)
            room[room < 0] = self.lookup.n_rooms
            base[by_room] = self.palette.class_room_rgb[self.cls[tri[by_room]], room]
        rgb = shade_points(base, cos, exposure, rng=rng)
        rgb[~hit] = _SKY_RGB
        return rgb


def _sensor_depth(t, prim, cos, is_window, *, sigma, missing_share, max_depth, rng) -> np.ndarray:
    """float32 (M,) depth (m) a sensor reports for one frame's rays, NaN where it gives none."""
    depth = np.where(prim >= 0, t, 0.0).astype(np.float32)  # misses: 0 until dropped below
    depth += rng.standard_normal(len(depth), dtype=np.float32) * np.float32(sigma) * depth**2
    bad = (prim < 0) | (depth > max_depth) | (depth <= 0)
    bad[prim >= 0] |= is_window[prim[prim >= 0]]
    n_drop = int(round(missing_share * len(depth)))
    if n_drop:  # grazing surfaces lose their depth first
        score = rng.random(len(depth), dtype=np.float32) * (1.5 - cos)
        bad[np.argpartition(score, len(depth) - n_drop)[len(depth) - n_drop:]] = True
    depth[bad] = np.nan
    return depth


def render_house_frames(
    house: House,
    *,
    width: int = _D.width,
    height: int = _D.height,
    fov_deg: float = _D.fov_deg,
    frames_per_room: int = _D.frames_per_room,
    camera_height_m: float = _D.camera_height_m,
    pitch_deg: float = _D.pitch_deg,
    views_per_object: int = _D.views_per_object,
    view_height_min_m: float = _D.view_height_min_m,
    view_height_max_m: float = _D.view_height_max_m,
    depth_noise_sigma: float = _D.depth_noise_sigma,
    missing_depth_share: float = _D.missing_depth_share,
    max_depth_m: float = _D.max_depth_m,
    pose_drift_m: float = _D.pose_drift_m,
    pose_drift_deg: float = _D.pose_drift_deg,
    seed: int = _D.seed,
    threads: int = 0,
    progress: bool = False,
) -> Iterator[Frame]:
    """Yield the frames of a walk through every room of ``house`` (deterministic per seed).

    Frames carry colour, depth (m, NaN = none), instances (object_id + 1) and the drifted pose;
    see the module docstring and ``RenderConfig`` for the arguments.
    """
    if depth_noise_sigma < 0 or not 0.0 <= missing_depth_share < 1.0 or max_depth_m <= 0:
        raise InputError("depth_noise_sigma must be >= 0, missing_depth_share in [0, 1), "
                         "max_depth_m > 0")
    if views_per_object < 0 or not 0.0 < view_height_min_m <= view_height_max_m:
        raise InputError("views_per_object must be >= 0 and 0 < view_height_min_m <= "
                         f"view_height_max_m, got {views_per_object}, {view_height_min_m}, "
                         f"{view_height_max_m}")
    base_seed = int(house.meta.get("seed", 0)) if isinstance(house.meta, dict) else 0
    rng = np.random.default_rng([base_seed, int(seed), 7])
    K = camera_matrix(width, height, fov_deg)
    renderer = _HouseRenderer(house, rng=rng, threads=threads)
    walk: list[CameraPose] = plan_walk(
        house.rooms, house.transitions, house.objects, house.levels,
        frames_per_room=frames_per_room, camera_height_m=camera_height_m, pitch_deg=pitch_deg,
        rng=rng, obstacles=door_leaf_footprints(house), views_per_object=views_per_object,
        height_range_m=(view_height_min_m, view_height_max_m),
    )
    true = np.stack([camera_to_world(p.position, p.yaw, p.pitch, p.roll) for p in walk])
    reported = drifted_poses(true, np.array([p.walked_m for p in walk]), drift_m=pose_drift_m,
                             drift_deg=pose_drift_deg, rng=rng)
    cam_dirs = _pixel_rays(K, width, height)
    n_px = width * height
    inv_norm = np.tile(1.0 / np.linalg.norm(cam_dirs, axis=1), _BATCH).astype(np.float32)
    starts = range(0, len(walk), _BATCH)
    for s in track(starts, description="render frames", disable=not progress):
        block = true[s:s + _BATCH].astype(np.float32)
        m = len(block) * n_px
        rays = np.empty((m, 6), np.float32)
        for b, pose in enumerate(block):  # one (P, 3) x (3, 3) product per frame
            rays[b * n_px:(b + 1) * n_px, :3] = pose[:3, 3]
            np.matmul(cam_dirs, pose[:3, :3].T, out=rays[b * n_px:(b + 1) * n_px, 3:])
        dirs = rays[:, 3:]
        t, prim, cos = renderer.cast(rays, inv_norm[:m])
        for b in range(len(block)):
            sl = slice(b * n_px, (b + 1) * n_px)
            exposure = (rng.uniform(0.9, 1.1) * rng.normal(1.0, 0.02, 3)).astype(np.float32)
            color = renderer.colours(block[b, :3, 3], dirs[sl], inv_norm[:n_px], t[sl], prim[sl],
                                     cos[sl], exposure, rng)
            depth = _sensor_depth(t[sl], prim[sl], cos[sl], renderer.is_window,
                                  sigma=depth_noise_sigma, missing_share=missing_depth_share,
                                  max_depth=max_depth_m, rng=rng)
            inst = np.where(prim[sl] >= 0, renderer.instances[np.maximum(prim[sl], 0)], 0)
            k = s + b
            yield Frame(id=f"{k:06d}", color=color.reshape(height, width, 3),
                        depth_m=depth.reshape(height, width), pose=reported[k], K=K.copy(),
                        instances=inst.astype(np.uint16).reshape(height, width), time=0.5 * k)


def house_for_scene(
    scene: Scene,
    *,
    min_rooms: int = 3,
    max_rooms: int = 15,
    two_storey_share: float = 0.15,
    heldout_styles: tuple[str, ...] = (),
) -> House:
    """Rebuild the generated house of a ``questmaps.synth`` scene from its seed and style.

    The builder arguments must be those the scene was generated with (a dataset's
    ``synth_params.json``); the rebuilt rooms are checked against the scene's, and a mismatch
    (or a scene that is not generated) raises ``InputError``.
    """
    from questmaps.synth.build import build_house

    meta = scene.meta or {}
    if "seed" not in meta or "style" not in meta:
        raise InputError(f"scene {scene.scene_id} has no generator seed and style: frames can "
                         "only be rendered for generated scenes")
    style = {k: v for k, v in meta["style"].items() if k != "n_rooms"}  # n_rooms is redrawn
    house = build_house(seed=int(meta["seed"]), min_rooms=min_rooms, max_rooms=max_rooms,
                        two_storey_share=two_storey_share, style=style,
                        heldout_styles=tuple(heldout_styles))
    same = len(house.rooms) == len(scene.rooms) and all(
        a.room_id == b.room_id and a.polygon.symmetric_difference(b.polygon).area < 1e-4
        for a, b in zip(house.rooms, scene.rooms)
    ) and len(house.objects) == len(scene.objects)
    if not same:
        raise InputError(f"scene {scene.scene_id}: the house rebuilt from seed {meta['seed']} "
                         "differs from the scene (pass the generator's min_rooms, max_rooms, "
                         "two_storey_share and heldout_styles)")
    return house


def render_scene_frames(
    scene_or_house: Scene | House,
    out_folder: str | Path,
    *,
    config: RenderConfig | None = None,
    build: dict | None = None,
    threads: int = 0,
    progress: bool = True,
    **overrides,
) -> Path:
    """Render the frames of a generated house into ``out_folder/frames`` (a scene folder's).

    scene_or_house: a ``House`` or a generated ``Scene`` (rebuilt by ``house_for_scene`` with the
    ``build`` keyword arguments). The camera and sensor settings are ``config`` (default
    ``RenderConfig()``) with keyword ``overrides`` (its field names). Returns the frames folder.
    """
    known = {f.name for f in dataclasses.fields(RenderConfig)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise InputError(f"unknown frames setting(s) {unknown} (known: {sorted(known)})")
    cfg = dataclasses.replace(config or RenderConfig(), **overrides)
    if isinstance(scene_or_house, Scene):
        house = house_for_scene(scene_or_house, **(build or {}))
    elif isinstance(scene_or_house, House):
        house = scene_or_house
    else:
        raise InputError(f"expected a Scene or a House, got {type(scene_or_house).__name__}")
    kwargs = dataclasses.asdict(cfg)
    depth_scale = kwargs.pop("depth_scale")
    frames = render_house_frames(house, threads=threads, progress=progress, **kwargs)
    meta = {"renderer": "questmaps.synth.render", "house_seed": int(house.meta.get("seed", 0)),
            "settings": dataclasses.asdict(cfg)}
    return write_frames(Path(out_folder) / "frames", frames, depth_scale=depth_scale, meta=meta)
