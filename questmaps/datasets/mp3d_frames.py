"""Matterport3D undistorted RGB-D -> ``questmaps.io.frames`` frames.

``undistorted_camera_parameters/<scan>.conf`` (ASCII, one command per line)::

    dataset matterport
    n_images <n>
    depth_directory undistorted_depth_images
    color_directory undistorted_color_images
    intrinsics_matrix <fx> 0 <cx>  0 <fy> <cy> 0 0 1
    scan <depth_image_filename> <color_image_filename> <camera-to-world, 16 values row-major>

An ``intrinsics_matrix`` holds for the ``scan`` lines after it (the files repeat it per camera).
The canonical Matterport camera looks along -z with +y up (OpenGL); our frames use the OpenCV
camera (x right, y down, z forward), so each pose is right-multiplied by diag(1, -1, -1, 1).
Depth PNGs are uint16 in 0.25 mm units (value / 4000 = metres, 0 = no reading), z-depth.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from questmaps.errors import InputError

MP3D_DEPTH_SCALE = 4000.0  # units per metre (0.25 mm)
OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class ConfScan:
    """One ``scan`` line: file names relative to the depth/colour folders, the camera-to-world
    pose (float64 (4, 4), OpenCV camera) and K (float64 (3, 3), pixels)."""

    depth: str
    color: str
    pose: np.ndarray
    K: np.ndarray
    line: int


@dataclass(frozen=True)
class CameraConf:
    depth_dir: str
    color_dir: str
    scans: tuple[ConfScan, ...]


def _numbers(cmd: str, fields: list[str], n: int, path: Path, lineno: int) -> np.ndarray:
    if len(fields) != n:
        raise InputError(f"line {lineno}: {cmd} needs {n} numbers, got {len(fields)}", path)
    try:
        return np.array([float(x) for x in fields], np.float64)
    except ValueError:
        raise InputError(f"line {lineno}: expected {n} numbers", path) from None


def read_camera_conf(path: str | Path) -> CameraConf:
    """Parse a ``.conf`` file. ``InputError`` naming the file and line on a malformed command,
    a scan before any intrinsics, or an ``n_images`` that disagrees with the scan lines."""
    path = Path(path)
    if not path.is_file():
        raise InputError("camera parameters (.conf) not found", path)
    n_images, K = None, None
    depth_dir, color_dir = "undistorted_depth_images", "undistorted_color_images"
    scans: list[ConfScan] = []
    for lineno, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        f = line.split()
        if not f or f[0].startswith("#"):
            continue
        cmd = f[0]
        if cmd == "dataset":
            continue
        if cmd == "n_images":
            if len(f) != 2 or not f[1].isdigit():
                raise InputError(f"line {lineno}: n_images needs one integer", path)
            n_images = int(f[1])
        elif cmd == "depth_directory" and len(f) == 2:
            depth_dir = f[1]
        elif cmd == "color_directory" and len(f) == 2:
            color_dir = f[1]
        elif cmd == "intrinsics_matrix":
            k = _numbers(cmd, f[1:], 9, path, lineno).reshape(3, 3)
            if k[0, 0] <= 0 or k[1, 1] <= 0:
                raise InputError(f"line {lineno}: focal lengths must be > 0", path)
            K = k
        elif cmd == "scan":
            if len(f) != 19:
                raise InputError(f"line {lineno}: scan needs 2 file names and 16 numbers, got {len(f) - 1} fields", path)
            if K is None:
                raise InputError(f"line {lineno}: scan before any intrinsics_matrix", path)
            m = _numbers(cmd, f[3:], 16, path, lineno).reshape(4, 4)
            scans.append(ConfScan(f[1], f[2], m @ OPENGL_TO_OPENCV, K, lineno))
        else:
            raise InputError(f"line {lineno}: unknown or malformed command {cmd!r}", path)
    if n_images is not None and n_images != len(scans):
        raise InputError(f"n_images says {n_images} but the file has {len(scans)} scan lines", path)
    return CameraConf(depth_dir, color_dir, tuple(scans))


def _image(path: Path, what: str) -> np.ndarray:
    if not path.is_file():
        raise InputError(f"{what} image not found", path)
    try:
        with Image.open(path) as im:
            return np.asarray(im)
    except (UnidentifiedImageError, OSError) as exc:
        raise InputError(f"unreadable {what} image ({exc.__class__.__name__})", path) from None


def load_rgbd(color_path: Path, depth_path: Path, *, depth_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """(colour uint8 (H, W, 3) at the depth image's size, depth float32 (H, W) m, NaN = none)."""
    depth = _image(depth_path, "depth")
    if depth.ndim != 2 or depth.dtype not in (np.uint16, np.int32, np.uint8):
        raise InputError(f"depth must be a 16-bit single-channel PNG, got {depth.dtype} {depth.shape}", depth_path)
    color = _image(color_path, "colour")
    if color.ndim == 2:
        color = np.repeat(color[..., None], 3, axis=2)
    color = np.ascontiguousarray(color[..., :3]).astype(np.uint8, copy=False)
    h, w = depth.shape
    if color.shape[:2] != (h, w):
        color = np.asarray(Image.fromarray(color).resize((w, h), Image.BILINEAR))
    depth_m = depth.astype(np.float32) / np.float32(depth_scale)
    depth_m[depth == 0] = np.nan
    return color, depth_m


def _frame_id(name: str, k: int) -> str:
    stem = re.sub(r"[^A-Za-z0-9_-]", "_", Path(name).stem)
    return stem or f"{k:06d}"


def iter_mp3d_frames(scan_dir: str | Path, scan: str, *, stride: int = 1,
                     max_frames: int | None = None) -> Iterator:
    """``questmaps.io.frames.Frame`` records of every ``stride``-th undistorted image of a scan
    (at most ``max_frames``), read lazily. Frame ids are the colour files' stems."""
    from questmaps.io.frames import Frame

    scan_dir = Path(scan_dir)
    if stride < 1:
        raise InputError(f"frame stride must be >= 1, got {stride}")
    conf = read_camera_conf(scan_dir / "undistorted_camera_parameters" / f"{scan}.conf")
    picked = conf.scans[::stride][: max_frames if max_frames is not None else None]
    for k, s in enumerate(picked):
        color, depth_m = load_rgbd(scan_dir / conf.color_dir / s.color, scan_dir / conf.depth_dir / s.depth,
                                   depth_scale=MP3D_DEPTH_SCALE)
        yield Frame(_frame_id(s.color, k), color, depth_m, s.pose, s.K)


def has_mp3d_frames(scan_dir: str | Path, scan: str) -> bool:
    return (Path(scan_dir) / "undistorted_camera_parameters" / f"{scan}.conf").is_file()
