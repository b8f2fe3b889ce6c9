"""Posed RGB-D frames: the ``frames/`` folder of a scene folder (schema ``FRAMES_SCHEMA_VERSION``).

::

    frames/
      frames.json           index: schema, depth_scale, width, height, intrinsics, camera, frames[]
      color/000000.png      uint8 RGB (PNG or JPG)
      depth/000000.png      uint16 PNG; metres = value / depth_scale; 0 = no depth
      instances/000000.png  optional uint16 PNG of per-pixel instance ids (0 = none)

Every pose is a 4x4 camera-to-world matrix in the OpenCV camera convention (x right, y down,
z forward); the world is the scene frame (metres, z up). ``docs/frames.md`` describes the format;
``questmaps.io.frames_index`` reads and checks the index (its names are re-exported here).

Bad input is refused with one ``InputError`` naming the file (malformed index, colour/depth count
mismatch, intrinsics that do not fit the image, an image of the wrong size or bit depth), or
skipped with a counted warning (a NaN or non-rigid pose, a frame with no valid depth).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from questmaps.errors import InputError
from questmaps.io.atomic import atomic_dir
from questmaps.io.frames_index import (
    DEFAULT_DEPTH_SCALE,
    FRAMES_SCHEMA_VERSION,
    INDEX_NAME,
    RIGID_TOL,
    FramesIndex,
    FrameSpec,
    has_frames,
    intrinsics_matrix,
    pose_problem,
    read_frames_index,
    resolve_frames_folder,
)

__all__ = [
    "DEFAULT_DEPTH_SCALE", "FRAMES_SCHEMA_VERSION", "INDEX_NAME", "RIGID_TOL", "Frame",
    "FrameSpec", "FrameStats", "FramesIndex", "depth_to_png", "has_frames", "intrinsics_matrix",
    "iter_frames", "load_frame", "pose_problem", "read_frames_index", "read_label_image",
    "resolve_frames_folder", "write_frames",
]

log = logging.getLogger(__name__)

_MAX_DEPTH_VALUE = np.iinfo(np.uint16).max


@dataclass
class Frame:
    """One posed RGB-D frame in memory.

    color: uint8 (H, W, 3) RGB.
    depth_m: float32 (H, W) metres along the camera z axis, NaN where there is no depth.
    pose: float64 (4, 4) camera-to-world (OpenCV camera; world = scene frame, m, z up).
    K: float64 (3, 3) pinhole intrinsics in pixels.
    instances: uint16 (H, W) per-pixel instance ids (0 = none), or None.
    """

    id: str
    color: np.ndarray
    depth_m: np.ndarray
    pose: np.ndarray
    K: np.ndarray
    instances: np.ndarray | None = None
    time: float | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth_m.shape


@dataclass
class FrameStats:
    """Counters that ``iter_frames`` fills while it reads (pass one in to see them)."""

    listed: int = 0
    read: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    depth_px: int = 0
    depth_px_missing: int = 0

    @property
    def missing_depth_share(self) -> float:
        return self.depth_px_missing / self.depth_px if self.depth_px else 0.0

    def skip(self, reason: str, n: int = 1) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + n


def _read_image(path: Path) -> np.ndarray:
    try:
        with Image.open(path) as im:
            im.load()
            if im.mode in ("I;16", "I;16B", "I;16L"):
                return np.asarray(im, dtype=np.uint16)
            if im.mode == "I":  # some writers store 16-bit PNGs as 32-bit mode I
                arr = np.asarray(im)
                if arr.min(initial=0) < 0 or arr.max(initial=0) > _MAX_DEPTH_VALUE:
                    raise InputError("holds values outside 16 bits", path)
                return arr.astype(np.uint16)
            return np.asarray(im)
    except (OSError, UnidentifiedImageError, ValueError) as e:
        raise InputError(f"not a readable image ({e})", path) from None


def read_label_image(path: str | Path, shape: tuple[int, int]) -> np.ndarray:
    """uint16 (H, W) ids of a one-channel 8/16-bit PNG (instance ids, 0 = none) of ``shape``;
    ``InputError`` naming the file when it is missing, unreadable, multi-channel or another size."""
    path = Path(path)
    if not path.is_file():
        raise InputError("instance image does not exist", path)
    ids = _read_image(path)
    if ids.ndim != 2 or ids.dtype not in (np.uint8, np.uint16):
        raise InputError(f"instances must be a one-channel 8/16-bit PNG, got {ids.dtype} "
                         f"{ids.shape}", path)
    if ids.shape != tuple(shape):
        raise InputError(f"is {ids.shape[1]}x{ids.shape[0]}, expected {shape[1]}x{shape[0]}",
                         path)
    return ids.astype(np.uint16, copy=False)


def load_frame(index: FramesIndex, spec: FrameSpec) -> Frame:
    """Read one frame's images; wrong size or bit depth raises ``InputError`` naming the file."""
    folder = index.folder
    cpath = folder / spec.color
    color = _read_image(cpath)
    if color.ndim == 2:
        color = np.repeat(color[:, :, None], 3, axis=2)
    if color.ndim != 3 or color.shape[2] not in (3, 4) or color.dtype != np.uint8:
        raise InputError(f"colour must be 8-bit RGB, got {color.dtype} {color.shape}", cpath)
    color = np.ascontiguousarray(color[:, :, :3])
    expect = (spec.height, spec.width)
    if color.shape[:2] != expect:
        raise InputError(
            f"is {color.shape[1]}x{color.shape[0]}, frames.json says {spec.width}x{spec.height}",
            cpath,
        )
    dpath = folder / spec.depth
    raw = _read_image(dpath)
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise InputError(f"depth must be a 16-bit one-channel PNG, got {raw.dtype} {raw.shape}",
                         dpath)
    if raw.shape != expect:
        raise InputError(
            f"is {raw.shape[1]}x{raw.shape[0]}, frames.json says {spec.width}x{spec.height}", dpath
        )
    depth = raw.astype(np.float32) / np.float32(index.depth_scale)
    depth[raw == 0] = np.nan
    instances = None
    if spec.instances is not None:
        instances = read_label_image(folder / spec.instances, expect)
    return Frame(id=spec.id, color=color, depth_m=depth, pose=spec.pose.copy(), K=spec.K.copy(),
                 instances=instances, time=spec.time)


def iter_frames(
    folder: str | Path,
    *,
    index: FramesIndex | None = None,
    stats: FrameStats | None = None,
    min_valid_depth: float = 0.0,
) -> Iterator[Frame]:
    """Yield the usable frames of a frames folder (or a scene folder's ``frames/``) in order.

    Frames whose valid-depth share is ``<= min_valid_depth`` (by default: no depth at all) are
    skipped and counted, like frames with a NaN or non-rigid pose; ``stats`` (if given) gets the
    counts and the share of missing depth pixels, and a warning sums them up at the end.
    """
    index = read_frames_index(folder) if index is None else index
    stats = FrameStats() if stats is None else stats
    stats.listed += len(index.frames) + sum(index.skipped.values())
    for reason, n in index.skipped.items():
        stats.skip(reason, n)
    for spec in index.frames:
        frame = load_frame(index, spec)
        valid = int(np.count_nonzero(np.isfinite(frame.depth_m)))
        total = frame.depth_m.size
        stats.depth_px += total
        stats.depth_px_missing += total - valid
        if valid <= min_valid_depth * total:
            stats.skip("no_depth")
            continue
        stats.read += 1
        yield frame
    no_depth = stats.skipped.get("no_depth", 0)
    if no_depth:
        log.warning("%s: skipped %d frames with no valid depth", index.folder, no_depth)


def _png(path: Path, array: np.ndarray) -> None:
    Image.fromarray(array).save(path, format="PNG")  # inside atomic_dir: no temp name needed


def _k_dict(K: np.ndarray) -> dict[str, float]:
    return {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]),
            "cy": float(K[1, 2])}


def depth_to_png(depth_m: np.ndarray, depth_scale: float = DEFAULT_DEPTH_SCALE) -> np.ndarray:
    """uint16 (H, W) depth image: round(metres * scale); NaN, <= 0 and out-of-range -> 0."""
    scaled = np.nan_to_num(np.asarray(depth_m, dtype=np.float64) * depth_scale, nan=0.0)
    scaled = np.rint(scaled)
    scaled[(scaled <= 0) | (scaled > _MAX_DEPTH_VALUE)] = 0
    return scaled.astype(np.uint16)


def write_frames(
    folder: str | Path,
    frames: Iterable[Frame],
    *,
    depth_scale: float = DEFAULT_DEPTH_SCALE,
    meta: dict | None = None,
) -> Path:
    """Write ``frames`` as a frames folder at ``folder`` (replaced whole, atomically).

    meta: free JSON-serialisable information stored as ``frames.json`` ``meta`` (who made the
    frames, with which settings).

    The first frame's size and intrinsics become the index defaults; frames that differ carry
    their own. Depth is stored as uint16 ``round(m * depth_scale)``; NaN and depths beyond
    65535 / depth_scale metres become 0 (no depth).
    """
    folder = Path(folder)
    if not depth_scale > 0:
        raise InputError(f"depth_scale must be > 0, got {depth_scale}", folder)
    entries: list[dict] = []
    head: dict = {}
    with atomic_dir(folder) as tmp:
        for sub in ("color", "depth"):
            (tmp / sub).mkdir()
        for frame in frames:
            h, w = frame.depth_m.shape
            if frame.color.shape != (h, w, 3) or frame.color.dtype != np.uint8:
                raise InputError(f"frame {frame.id!r}: colour must be uint8 ({h}, {w}, 3), got "
                                 f"{frame.color.dtype} {frame.color.shape}", folder)
            if not head:
                head = {"width": w, "height": h, "intrinsics": _k_dict(frame.K)}
            entry: dict = {"id": frame.id, "color": f"color/{frame.id}.png",
                           "depth": f"depth/{frame.id}.png",
                           "pose": np.asarray(frame.pose, dtype=np.float64).tolist()}
            _png(tmp / entry["color"], np.ascontiguousarray(frame.color))
            _png(tmp / entry["depth"], depth_to_png(frame.depth_m, depth_scale))
            if frame.instances is not None:
                if frame.instances.shape != (h, w):
                    raise InputError(f"frame {frame.id!r}: instances shape "
                                     f"{frame.instances.shape} != depth ({h}, {w})", folder)
                (tmp / "instances").mkdir(exist_ok=True)
                entry["instances"] = f"instances/{frame.id}.png"
                _png(tmp / entry["instances"], frame.instances.astype(np.uint16))
            if (w, h) != (head["width"], head["height"]):
                entry["width"], entry["height"] = w, h
            if (w, h) != (head["width"], head["height"]) or _k_dict(frame.K) != head["intrinsics"]:
                entry["intrinsics"] = _k_dict(frame.K)
            if frame.time is not None:
                entry["time"] = float(frame.time)
            entries.append(entry)
        if not entries:
            raise InputError("no frames to write", folder)
        doc = {"schema": FRAMES_SCHEMA_VERSION, "depth_scale": float(depth_scale), **head,
               "camera": "opencv", "meta": dict(meta or {}), "frames": entries}
        (tmp / INDEX_NAME).write_text(json.dumps(doc, indent=1))
    return folder
