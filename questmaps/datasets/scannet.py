"""ScanNet scans -> questmaps Scenes (points, one level, objects) and exported frames -> frames/.

Layout (ScanNet v2 as downloaded; ``<root>`` may hold ``scans/``)::

    <root>/<scene>/<scene>_vh_clean_2.ply                     mesh (vertices + colours), metres
    <root>/<scene>/<scene>.txt                                 metadata: axisAlignment = 16 numbers
    <root>/<scene>/<scene>.aggregation.json                    optional: segGroups (objectId, label, segments)
    <root>/<scene>/<scene>_vh_clean_2.0.010000.segs.json       optional: segIndices, one per vertex
    <root>/<scene>/exported/{color,depth,pose,intrinsic}/      optional: what ScanNet's SensReader
        writes (color/<i>.jpg, depth/<i>.png uint16 mm, pose/<i>.txt 4x4 camera-to-world,
        intrinsic/intrinsic_depth.txt 4x4); the folders may also sit in <scene>/ itself
    <root>/<scene>/instance-filt/<i>.png                       optional: 2D instances (objectId + 1)
    <root>/scannetv2-labels.combined.tsv                       optional: raw label -> mpcat40

Points are the mesh vertices, turned by the axis alignment when the metadata has one (the frames'
poses are turned with them). A scan is one room of one storey: one level, its floor the densest
low height band of the points, no ceiling (many scans have none). Objects: one per aggregation
group, an oriented box (vertical axis, horizontal PCA axes) over its vertices, category the
mpcat40 name of its label when the label table is there, else the raw label; structure
(wall/floor/ceiling) is left out.
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from questmaps.datasets.mesh_sampling import mesh_vertices
from questmaps.datasets.mp3d_frames import load_rgbd
from questmaps.errors import InputError
from questmaps.scene import Level, ObjectGT, Scene

_SCENE = re.compile(r"^scene\d{4}_\d{2}$")
LABELS_TSV = "scannetv2-labels.combined.tsv"
FLOOR_BIN_M = 0.02
# mpcat40 classes that are structure or nothing (as questmaps.datasets.matterport3d leaves out)
STRUCTURE_CLASSES = frozenset({"void", "wall", "floor", "ceiling", "unlabeled", "misc", "objects", ""})


def _scans_root(root: Path) -> Path:
    if not root.is_dir():
        raise InputError("ScanNet folder not found", root)
    return root / "scans" if (root / "scans").is_dir() else root


def list_scannet_scenes(root: str | Path) -> list[str]:
    root = _scans_root(Path(root))
    return sorted(p.name for p in root.iterdir() if p.is_dir() and (p / f"{p.name}_vh_clean_2.ply").is_file())


def scannet_scene_dir(root: str | Path, scene: str) -> Path:
    d = _scans_root(Path(root)) / scene
    if not (d / f"{scene}_vh_clean_2.ply").is_file():
        raise InputError(f"no {scene}_vh_clean_2.ply", d)
    return d


def read_axis_alignment(path: Path) -> np.ndarray | None:
    """The 4x4 ``axisAlignment`` of a ScanNet metadata file, or None when it has none."""
    if not path.is_file():
        return None
    for lineno, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        key, _, value = line.partition("=")
        if key.strip() == "axisAlignment":
            try:
                m = np.array(value.split(), np.float64)
            except ValueError:
                raise InputError(f"line {lineno}: axisAlignment must be 16 numbers", path) from None
            if m.size != 16:
                raise InputError(f"line {lineno}: axisAlignment has {m.size} numbers, expected 16", path)
            return m.reshape(4, 4)
    return None


def _json(path: Path, key: str) -> dict:
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON ({exc.msg} at line {exc.lineno})", path) from None
    if not isinstance(doc, dict) or not isinstance(doc.get(key), list):
        raise InputError(f"no {key!r} list", path)
    return doc


def read_label_table(path: Path) -> dict[str, str]:
    """raw_category -> mpcat40 name from ``scannetv2-labels.combined.tsv`` ({} without it)."""
    if not path.is_file():
        return {}
    rows = list(csv.DictReader(path.read_text().splitlines(), delimiter="\t"))
    if rows and not {"raw_category", "mpcat40"} <= set(rows[0]):
        raise InputError("label table needs the columns raw_category and mpcat40", path)
    return {r["raw_category"]: r["mpcat40"] for r in rows}


def instance_boxes(points: np.ndarray, seg_indices: np.ndarray, groups: list[dict], *,
                   labels: dict[str, str], agg_path: Path) -> list[ObjectGT]:
    """One oriented box per aggregation group over the vertices of its segments."""
    out = []
    for i, g in enumerate(groups):
        if not isinstance(g, dict) or not {"label", "segments"} <= set(g):
            raise InputError(f"segGroups[{i}] needs label and segments", agg_path)
        raw = str(g["label"])
        cat = labels.get(raw, raw) if labels else raw
        if cat in STRUCTURE_CLASSES or raw in ("wall", "floor", "ceiling"):
            continue
        p = points[np.isin(seg_indices, np.asarray(g["segments"], np.int64))].astype(np.float64)
        if len(p) < 3:
            continue
        xy = p[:, :2] - p[:, :2].mean(axis=0)
        _, _, vt = np.linalg.svd(xy, full_matrices=False)
        a0 = np.array([vt[0, 0], vt[0, 1], 0.0])
        rot = np.stack([a0, np.cross([0.0, 0.0, 1.0], a0), [0.0, 0.0, 1.0]], axis=1)
        local = p @ rot
        lo, hi = local.min(axis=0), local.max(axis=0)
        out.append(ObjectGT(int(g.get("objectId", i)), -1, 0, cat, rot @ ((lo + hi) / 2), rot, (hi - lo) / 2))
    return out


def floor_height(points: np.ndarray) -> float:
    """z of the densest ``FLOOR_BIN_M`` band among the lowest 30 % of the points."""
    z = np.sort(points[:, 2])
    low = z[: max(1, int(len(z) * 0.3))]
    bins = np.arange(low[0], low[-1] + 2 * FLOOR_BIN_M, FLOOR_BIN_M)
    hist, edges = np.histogram(low, bins=bins)
    k = int(np.argmax(hist))
    return float((edges[k] + edges[k + 1]) / 2)


def load_scannet_scene(root: str | Path, scene: str) -> Scene:
    d = scannet_scene_dir(root, scene)
    ply = d / f"{scene}_vh_clean_2.ply"
    points, colors = mesh_vertices(ply)
    align = read_axis_alignment(d / f"{scene}.txt")
    if align is not None:
        points = (points.astype(np.float64) @ align[:3, :3].T + align[:3, 3]).astype(np.float32)
    objects: list[ObjectGT] = []
    aggs = [d / f"{scene}.aggregation.json", d / f"{scene}_vh_clean.aggregation.json"]
    agg = next((p for p in aggs if p.is_file()), None)
    if agg is not None:
        segs_path = d / f"{scene}_vh_clean_2.0.010000.segs.json"
        if not segs_path.is_file():
            raise InputError(f"{agg.name} needs {segs_path.name}", segs_path)
        seg = np.asarray(_json(segs_path, "segIndices")["segIndices"], np.int64)
        if len(seg) != len(points):
            raise InputError(f"segIndices has {len(seg)} entries but {ply.name} has {len(points)} vertices", segs_path)
        objects = instance_boxes(points, seg, _json(agg, "segGroups")["segGroups"],
                                 labels=read_label_table(Path(root) / LABELS_TSV), agg_path=agg)
    meta = {"source": "scannet", "axis_aligned": align is not None}
    return Scene(scene_id=scene, points=points, colors=colors,
                 levels=[Level(0, floor_height(points), None)], objects=objects, meta=meta)


def _exported(d: Path) -> Path | None:
    for cand in (d / "exported", d):
        if (cand / "pose").is_dir() and (cand / "depth").is_dir() and (cand / "color").is_dir():
            return cand
    return None


def has_scannet_frames(root: str | Path, scene: str) -> bool:
    return _exported(scannet_scene_dir(root, scene)) is not None


def _matrix4(path: Path) -> np.ndarray:
    try:
        m = np.array(path.read_text().split(), np.float64)
    except ValueError:
        raise InputError("expected a 4x4 matrix of numbers", path) from None
    if m.size != 16:
        raise InputError(f"expected 16 numbers (4x4), got {m.size}", path)
    return m.reshape(4, 4)


def iter_scannet_frames(root: str | Path, scene: str, *, stride: int = 1,
                        max_frames: int | None = None) -> Iterator:
    """Frames of the exported sequence: every ``stride``-th frame with a valid pose; colour
    resized to the depth size, depth intrinsics; per-pixel instances from ``instance-filt/``
    when it is there (ScanNet's ids: aggregation objectId + 1, as the objects' ``object_id + 1``)."""
    from questmaps.io.frames import Frame, pose_problem

    d = scannet_scene_dir(root, scene)
    ex = _exported(d)
    if ex is None:
        raise InputError("no exported frames (color/, depth/, pose/)", d)
    K = _matrix4(ex / "intrinsic" / "intrinsic_depth.txt")[:3, :3] if (ex / "intrinsic" / "intrinsic_depth.txt").is_file() else None
    if K is None:
        raise InputError("intrinsic/intrinsic_depth.txt not found", ex)
    align = read_axis_alignment(d / f"{scene}.txt")
    inst_dir = next((p for p in (ex / "instance-filt", d / "instance-filt") if p.is_dir()), None)
    ids = sorted((p.stem for p in (ex / "pose").glob("*.txt")), key=lambda s: (len(s), s))
    if not ids:
        raise InputError("no pose/*.txt files", ex / "pose")
    n = 0
    for fid in ids[::stride]:
        if max_frames is not None and n >= max_frames:
            return
        pose = _matrix4(ex / "pose" / f"{fid}.txt")
        if pose_problem(pose) is not None:  # ScanNet marks lost tracking with -inf poses
            continue
        if align is not None:
            pose = align @ pose
        color_path = next((ex / "color" / f"{fid}{s}" for s in (".jpg", ".png") if (ex / "color" / f"{fid}{s}").is_file()),
                          ex / "color" / f"{fid}.jpg")
        color, depth_m = load_rgbd(color_path, ex / "depth" / f"{fid}.png", depth_scale=1000.0)
        inst = _instances(inst_dir / f"{fid}.png", depth_m.shape) if inst_dir is not None else None
        n += 1
        yield Frame(f"{int(fid):06d}" if fid.isdigit() else fid, color, depth_m, pose, K, instances=inst)


def _instances(path: Path, shape: tuple[int, int]) -> np.ndarray | None:
    """A 2D instance image (ids = aggregation objectId + 1, 0 = none) at the depth size."""
    if not path.is_file():
        return None
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            if im.size != (shape[1], shape[0]):
                im = im.resize((shape[1], shape[0]), Image.NEAREST)
            ids = np.asarray(im)
    except (UnidentifiedImageError, OSError) as exc:
        raise InputError(f"unreadable instance image ({exc.__class__.__name__})", path) from None
    if ids.ndim != 2:
        raise InputError(f"instance image must be single-channel, got shape {ids.shape}", path)
    return ids.astype(np.uint16)
