"""The index of a frames folder, ``frames.json``: read and validated, images not yet read.

The format is described in ``questmaps.io.frames`` and ``docs/frames.md``. A malformed index, a
colour/depth count mismatch, a missing image file or intrinsics that do not fit the image size
raise ``InputError`` naming the file; NaN and non-rigid poses are skipped and counted.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from questmaps.errors import InputError

log = logging.getLogger(__name__)

FRAMES_SCHEMA_VERSION = "1.0"
INDEX_NAME = "frames.json"
DEFAULT_DEPTH_SCALE = 1000.0
RIGID_TOL = 1e-3  # max |R^T R - I| and |det R - 1| accepted as a rotation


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
