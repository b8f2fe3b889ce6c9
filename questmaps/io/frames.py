"""Posed RGB-D frames: the ``frames/`` folder of a scene folder (schema ``FRAMES_SCHEMA_VERSION``).

::

    frames/
      frames.json           index: schema, depth_scale, width, height, intrinsics, camera, frames[]
      color/000000.png      uint8 RGB (PNG or JPG)
      depth/000000.png      uint16 PNG; metres = value / depth_scale; 0 = no depth
      instances/000000.png  optional uint16 PNG of per-pixel instance ids (0 = none)

Every pose is a 4x4 camera-to-world matrix in the OpenCV camera convention (x right, y down,
z forward); the world is the scene frame (metres, z up). ``docs/frames.md`` describes the format.

Bad input is refused with one ``InputError`` naming the file (malformed index, colour/depth count
mismatch, intrinsics that do not fit the image, an image of the wrong size or bit depth), or
skipped with a counted warning (a NaN or non-rigid pose, a frame with no valid depth).
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from questmaps.errors import InputError
from questmaps.io.atomic import atomic_dir

log = logging.getLogger(__name__)

FRAMES_SCHEMA_VERSION = "1.0"
INDEX_NAME = "frames.json"
DEFAULT_DEPTH_SCALE = 1000.0
RIGID_TOL = 1e-3  # max |R^T R - I| and |det R - 1| accepted as a rotation
_MAX_DEPTH_VALUE = np.iinfo(np.uint16).max


@dataclass(frozen=True)
class FrameSpec:
    """One entry of ``frames.json``, validated; images not yet read.

    color, depth, instances: paths relative to the frames folder (instances None if absent).
    pose: float64 (4, 4) camera-to-world, OpenCV camera, world = scene frame (m, z up).
    K: float64 (3, 3) pinhole intrinsics in pixels.
    width, height: image size in pixels.
    """

    id: str
    color: str
    depth: str
    pose: np.ndarray
    K: np.ndarray
    width: int
    height: int
    instances: str | None = None
    time: float | None = None


@dataclass(frozen=True)
class FramesIndex:
    """A validated ``frames.json``: the frames kept, and how many were skipped and why."""

    folder: Path
    depth_scale: float
    frames: tuple[FrameSpec, ...]
    skipped: dict[str, int] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)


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


def intrinsics_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """float64 (3, 3) pinhole matrix."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)


def pose_problem(pose: np.ndarray) -> str | None:
    """Why ``pose`` is not a finite rigid 4x4 transform (``"nan_pose"`` / ``"non_rigid_pose"``)."""
    if not np.all(np.isfinite(pose)):
        return "nan_pose"
    rot = pose[:3, :3]
    if (
        np.abs(rot.T @ rot - np.eye(3)).max() > RIGID_TOL
        or abs(np.linalg.det(rot) - 1.0) > RIGID_TOL
        or np.abs(pose[3] - [0.0, 0.0, 0.0, 1.0]).max() > 1e-6
    ):
        return "non_rigid_pose"
    return None


def resolve_frames_folder(folder: str | Path) -> Path:
    """The folder holding ``frames.json``: ``folder`` itself or its ``frames/`` subfolder."""
    folder = Path(folder)
    if (folder / INDEX_NAME).is_file():
        return folder
    if (folder / "frames" / INDEX_NAME).is_file():
        return folder / "frames"
    raise InputError(f"no {INDEX_NAME} here or in frames/ (not a frames folder)", folder)


def has_frames(folder: str | Path) -> bool:
    """Whether ``folder`` (a scene folder or a frames folder) has a frames index."""
    folder = Path(folder)
    return (folder / INDEX_NAME).is_file() or (folder / "frames" / INDEX_NAME).is_file()


def _number(value, what: str, path: Path, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(f"{what} must be a finite number, got {value!r}", path)
    if positive and value <= 0:
        raise InputError(f"{what} must be > 0, got {value!r}", path)
    return float(value)


def _size(value, what: str, path: Path) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise InputError(f"{what} must be a positive integer, got {value!r}", path)
    return value


def _intrinsics(raw, width: int, height: int, what: str, path: Path) -> np.ndarray:
    if not isinstance(raw, dict) or not {"fx", "fy", "cx", "cy"} <= raw.keys():
        raise InputError(f"{what} needs fx, fy, cx, cy", path)
    fx = _number(raw["fx"], f"{what} fx", path, positive=True)
    fy = _number(raw["fy"], f"{what} fy", path, positive=True)
    cx = _number(raw["cx"], f"{what} cx", path)
    cy = _number(raw["cy"], f"{what} cy", path)
    if not (0.0 <= cx <= width and 0.0 <= cy <= height):
        raise InputError(
            f"{what} (cx={cx:g}, cy={cy:g}) do not fit a {width}x{height} image", path
        )
    return intrinsics_matrix(fx, fy, cx, cy)


def _relative_file(folder: Path, rel, what: str, path: Path) -> str:
    if not isinstance(rel, str) or not rel:
        raise InputError(f"{what} must be a relative path string, got {rel!r}", path)
    p = Path(rel)
    if p.is_absolute() or ".." in p.parts:
        raise InputError(f"{what} {rel!r} must be relative and inside the frames folder", path)
    return rel


def read_frames_index(folder: str | Path) -> FramesIndex:
    """Read and validate ``frames.json`` of a frames folder (or of a scene folder's ``frames/``).

    Frames with a NaN or non-rigid pose are skipped and counted (``FramesIndex.skipped``, and a
    warning); a malformed index, a colour/depth count mismatch, a missing image file or
    intrinsics that do not fit the image size raise ``InputError`` naming the file.
    """
    folder = resolve_frames_folder(folder)
    path = folder / INDEX_NAME
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"not readable JSON ({e})", path) from None
    if not isinstance(doc, dict):
        raise InputError("must hold a JSON object", path)
    schema = str(doc.get("schema", ""))
    if schema.split(".")[0] != FRAMES_SCHEMA_VERSION.split(".")[0]:
        raise InputError(
            f"schema {schema or 'missing'!r}; this version reads {FRAMES_SCHEMA_VERSION}", path
        )
    camera = doc.get("camera", "opencv")
    if camera != "opencv":
        raise InputError(f"camera {camera!r}: only 'opencv' poses (x right, y down, z fwd)", path)
    depth_scale = _number(doc.get("depth_scale", DEFAULT_DEPTH_SCALE), "depth_scale", path,
                          positive=True)
    width = _size(doc.get("width"), "width", path)
    height = _size(doc.get("height"), "height", path)
    default_k = (
        _intrinsics(doc["intrinsics"], width, height, "intrinsics", path)
        if "intrinsics" in doc else None
    )
    entries = doc.get("frames")
    if not isinstance(entries, list):
        raise InputError("'frames' must be a list", path)
    if not entries:
        raise InputError("lists no frames", path)

    specs: list[FrameSpec] = []
    skipped: dict[str, int] = {}
    n_color = n_depth = 0
    first_missing: str | None = None
    seen: set[str] = set()
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise InputError(f"frames[{i}] must be an object", path)
        fid = str(entry.get("id", f"{i:06d}"))
        where = f"frame {fid!r}"
        if fid in seen:
            raise InputError(f"{where} listed twice", path)
        seen.add(fid)
        color = entry.get("color")
        depth = entry.get("depth")
        present = []
        for rel, kind in ((color, "colour"), (depth, "depth")):
            ok = rel is not None and (folder / _relative_file(folder, rel, where, path)).is_file()
            present.append(ok)
            if not ok and first_missing is None:
                first_missing = f"{where} {kind} {rel or '(none)'}"
        n_color += present[0]
        n_depth += present[1]
        if not all(present):
            continue  # the count mismatch is reported once, below
        instances = entry.get("instances")
        if instances is not None:
            _relative_file(folder, instances, where, path)
            if not (folder / instances).is_file():
                raise InputError(f"{where}: instance image {instances} does not exist", path)
        w = _size(entry.get("width", width), f"{where} width", path)
        h = _size(entry.get("height", height), f"{where} height", path)
        if "intrinsics" in entry:
            k = _intrinsics(entry["intrinsics"], w, h, f"{where} intrinsics", path)
        elif default_k is None:
            raise InputError(f"{where} has no intrinsics and there is no default", path)
        elif (w, h) != (width, height):
            raise InputError(f"{where} is {w}x{h} but gives no intrinsics of its own", path)
        else:
            k = default_k
        try:
            pose = np.asarray(entry.get("pose"), dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"{where}: pose must be a 4x4 list of numbers", path) from None
        if pose.shape != (4, 4):
            raise InputError(f"{where}: pose must be 4x4, got shape {pose.shape}", path)
        problem = pose_problem(pose)
        if problem:
            skipped[problem] = skipped.get(problem, 0) + 1
            continue
        t = entry.get("time")
        specs.append(
            FrameSpec(
                id=fid, color=color, depth=depth, pose=pose, K=k, width=w, height=h,
                instances=instances,
                time=None if t is None else _number(t, f"{where} time", path),
            )
        )
    if n_color != n_depth or n_color != len(entries):
        raise InputError(
            f"{len(entries)} frames listed but {n_color} colour and {n_depth} depth images "
            f"found (first missing: {first_missing})",
            path,
        )
    if skipped:
        log.warning("%s: skipped %s", path, ", ".join(f"{n} {r}" for r, n in skipped.items()))
    if not specs:
        raise InputError(f"no usable frames (skipped: {skipped})", path)
    meta = doc.get("meta", {})
    if not isinstance(meta, dict):
        raise InputError("'meta' must be an object", path)
    return FramesIndex(folder=folder, depth_scale=depth_scale, frames=tuple(specs),
                       skipped=skipped, meta=meta)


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
