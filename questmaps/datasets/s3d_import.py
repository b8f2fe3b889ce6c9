"""A Structured3D scene folder -> a questmaps Scene (points, one level, rooms, doors, windows)
and its perspective renderings -> frames.

Layout (as the official ZIPs unpack)::

    <root>/scene_<id>/annotation_3d.json
    <root>/scene_<id>/point_cloud.ply                     optional, mm or m (detected)
    <root>/scene_<id>/2D_rendering/<room>/panorama/camera_xyz.txt          camera centre (mm)
    <root>/scene_<id>/2D_rendering/<room>/panorama/full/depth.png          uint16 mm, equirect.
    <root>/scene_<id>/2D_rendering/<room>/panorama/full/rgb_rawlight.png
    <root>/scene_<id>/2D_rendering/<room>/perspective/full/<pos>/{rgb_rawlight,depth}.png
    <root>/scene_<id>/2D_rendering/<room>/perspective/full/<pos>/camera_pose.txt
    <root>/scene_<id>/2D_rendering/<room>/perspective/full/<pos>/{instance,semantic}.png  optional
    <root>/scene_<id>/bbox_3d.json                        optional: objects (``s3d_objects``)

Points: ``point_cloud.ply`` when present, else every panorama back-projected as RoomFormer's
preprocessing does (row r -> elevation 90 - 180 r / H degrees, column c -> azimuth
360 c / W - 180 degrees, ray distance in mm, depths <= 500 mm dropped), voxel-downsampled.

``camera_pose.txt`` is ``vx vy vz tx ty tz ux uy uz xfov yfov 1``: eye (mm), view direction, up,
half field-of-view angles (rad). The OpenCV camera has x = view x up, y = view x x, z = view;
fx = (W / 2) / tan(xfov), fy = (H / 2) / tan(yfov), principal point at the image centre.
Perspective depth is read as z-depth (``depth_is_ray`` converts ray distances).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from questmaps.datasets.mp3d_frames import load_rgbd
from questmaps.datasets.s3d_objects import frame_instances, read_s3d_objects
from questmaps.datasets.structured3d import (
    MM_PER_M,
    door_transitions,
    official_split,
    read_annotation_3d,
    window_records,
)
from questmaps.errors import InputError
from questmaps.scene import Level, RoomGT, Scene

PANO_MIN_DEPTH_MM = 500.0
RGB_NAMES = ("rgb_rawlight.png", "rgb_coldlight.png", "rgb_warmlight.png")


def list_s3d_scenes(root: str | Path) -> list[str]:
    root = Path(root)
    if not root.is_dir():
        raise InputError("Structured3D folder not found", root)
    if (root / "Structured3D").is_dir():
        root = root / "Structured3D"
    return sorted(p.name for p in root.iterdir() if p.is_dir() and (p / "annotation_3d.json").is_file()
                  and p.name.startswith("scene_"))


def s3d_scene_dir(root: str | Path, scene: str) -> Path:
    root = Path(root)
    if (root / "Structured3D").is_dir():
        root = root / "Structured3D"
    d = root / scene
    if not (d / "annotation_3d.json").is_file():
        raise InputError(f"no annotation_3d.json for scene {scene!r}", d)
    return d


def _text_numbers(path: Path, n: int) -> np.ndarray:
    if not path.is_file():
        raise InputError("camera file not found", path)
    try:
        vals = np.array(path.read_text().split(), np.float64)
    except ValueError:
        raise InputError(f"expected {n} numbers", path) from None
    if len(vals) < n:
        raise InputError(f"expected {n} numbers, got {len(vals)}", path)
    return vals[:n]


def _rgb(folder: Path) -> Path:
    for name in RGB_NAMES:
        if (folder / name).is_file():
            return folder / name
    raise InputError(f"no colour image ({' / '.join(RGB_NAMES)})", folder)


def panorama_points(depth_mm: np.ndarray, center_mm: np.ndarray, *,
                    min_depth_mm: float = PANO_MIN_DEPTH_MM) -> tuple[np.ndarray, np.ndarray]:
    """World points (float64 (K, 3) mm) of an equirectangular depth panorama, and the flat pixel
    indices they come from (depths <= ``min_depth_mm`` dropped)."""
    h, w = depth_mm.shape
    keep = np.flatnonzero(depth_mm.reshape(-1) > min_depth_mm)
    rows, cols = np.divmod(keep, w)
    alpha = np.deg2rad(90.0 - rows * (180.0 / h))
    beta = np.deg2rad(cols * (360.0 / w) - 180.0)
    d = depth_mm.reshape(-1)[keep].astype(np.float64)
    xy = d * np.cos(alpha)
    pts = np.stack([xy * np.sin(beta), xy * np.cos(beta), d * np.sin(alpha)], axis=1)
    return pts + center_mm[None, :], keep


def panoramas_cloud(scene_path: Path, *, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Points (float32 (N, 3) m) and colours of every room panorama of a scene."""
    rend = scene_path / "2D_rendering"
    if not rend.is_dir():
        raise InputError("no point_cloud.ply and no 2D_rendering/ panoramas", scene_path)
    pts, cols = [], []
    for room in sorted(p for p in rend.iterdir() if p.is_dir()):
        full = room / "panorama" / "full"
        if not (full / "depth.png").is_file():
            continue
        center = _text_numbers(room / "panorama" / "camera_xyz.txt", 3)
        color, depth_mm = load_rgbd(_rgb(full), full / "depth.png", depth_scale=1.0)
        p, idx = panorama_points(np.nan_to_num(depth_mm, nan=0.0), center)
        pts.append(p / MM_PER_M)
        cols.append(color.reshape(-1, 3)[idx])
    if not pts:
        raise InputError("no panorama depth (2D_rendering/<room>/panorama/full/depth.png)", rend)
    points, colors = np.concatenate(pts).astype(np.float32), np.concatenate(cols)
    if voxel_m > 0 and len(points):
        points, colors = voxel_downsample(points, colors, voxel_m)
    return points, colors


def voxel_downsample(points: np.ndarray, colors: np.ndarray | None, voxel_m: float):
    """One point (the first) per ``voxel_m`` cube; colours follow their points."""
    keys = np.floor(points / voxel_m).astype(np.int64)
    keys -= keys.min(axis=0)
    flat = np.ravel_multi_index(keys.T, tuple(keys.max(axis=0) + 1))  # one int64 per voxel
    _, first = np.unique(flat, return_index=True)
    first.sort()
    return points[first], None if colors is None else colors[first]


def load_s3d_scene(root: str | Path, scene: str, *, voxel_m: float = 0.02) -> Scene:
    """Read one Structured3D scene into a Scene (level 0 from z = 0 to the rooms' median
    ceiling; meta: split, source labels, windows, exterior doors)."""
    from questmaps.io.pointcloud import read_points

    d = s3d_scene_dir(root, scene)
    ann = read_annotation_3d(d / "annotation_3d.json")
    if (d / "point_cloud.ply").is_file():
        points, colors = read_points(d / "point_cloud.ply", units="auto", allow_mm_conversion=True)
        if voxel_m > 0 and len(points):
            points, colors = voxel_downsample(points, colors, voxel_m)
        points_source = "point_cloud.ply"
    else:
        points, colors = panoramas_cloud(d, voxel_m=voxel_m)
        points_source = "panoramas"
    ceilings = [r.ceiling_z for r in ann.rooms if r.ceiling_z is not None]
    level = Level(0, 0.0, float(np.median(ceilings)) if ceilings else None)
    rooms = [RoomGT(r.id, 0, r.label, r.polygon) for r in ann.rooms]
    transitions, exterior = door_transitions(ann)
    meta = {
        "source": "structured3d", "split": official_split(scene), "points_source": points_source,
        "source_labels": {str(r.id): r.type for r in ann.rooms},
        "windows": window_records(ann), "exterior_doors": exterior,
    }
    return Scene(scene_id=scene, points=points, colors=colors, levels=[level], rooms=rooms,
                 transitions=transitions, objects=read_s3d_objects(d, rooms), meta=meta)


def camera_from_pose_file(path: Path, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(pose float64 (4, 4) camera-to-world in metres, OpenCV camera; K float64 (3, 3))."""
    v = _text_numbers(path, 11)
    eye, view, up = v[0:3] / MM_PER_M, v[3:6], v[6:9]
    if np.linalg.norm(view) == 0 or np.linalg.norm(np.cross(view, up)) == 0:
        raise InputError("degenerate view / up directions", path)
    z = view / np.linalg.norm(view)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, y, z], axis=1)
    pose[:3, 3] = eye
    if not (0 < v[9] < np.pi / 2 and 0 < v[10] < np.pi / 2):
        raise InputError(f"half field-of-view angles must be in (0, pi/2) rad, got {v[9]}, {v[10]}", path)
    cx, cy = width / 2.0, height / 2.0
    K = np.array([[cx / np.tan(v[9]), 0, cx], [0, cy / np.tan(v[10]), cy], [0, 0, 1.0]])
    return pose, K


def iter_s3d_frames(root: str | Path, scene: str, *, depth_is_ray: bool = False,
                    max_frames: int | None = None) -> Iterator:
    """``questmaps.io.frames.Frame`` records of the scene's perspective renderings
    (ids ``<room>_<position>``)."""
    from questmaps.io.frames import Frame

    rend = s3d_scene_dir(root, scene) / "2D_rendering"
    folders = sorted(rend.glob("*/perspective/full/*")) if rend.is_dir() else []
    n = 0
    for pos in folders:
        if not (pos / "camera_pose.txt").is_file():
            continue
        if max_frames is not None and n >= max_frames:
            return
        color, depth_m = load_rgbd(_rgb(pos), pos / "depth.png", depth_scale=MM_PER_M)
        h, w = depth_m.shape
        pose, K = camera_from_pose_file(pos / "camera_pose.txt", w, h)
        if depth_is_ray:
            u, v = np.meshgrid(np.arange(w), np.arange(h))
            r = np.sqrt(((u - K[0, 2]) / K[0, 0]) ** 2 + ((v - K[1, 2]) / K[1, 1]) ** 2 + 1.0)
            depth_m = (depth_m / r).astype(np.float32)
        n += 1
        yield Frame(f"{pos.parts[-4]}_{pos.name}", color, depth_m, pose, K,
                    instances=frame_instances(pos, depth_m.shape))


def has_s3d_frames(root: str | Path, scene: str) -> bool:
    rend = s3d_scene_dir(root, scene) / "2D_rendering"
    return rend.is_dir() and any(rend.glob("*/perspective/full/*/camera_pose.txt"))
