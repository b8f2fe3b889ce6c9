"""Object maps people already have -> ``ObjectRecords`` (then the objects table).

- a ConceptGraphs saved map (``pcd_saves/*.pkl.gz``): gzip pickle of a dict whose ``objects`` is a
  list of dicts with ``pcd_np`` (n, 3), ``bbox_np`` (8, 3) box corners, ``clip_ft`` (D,),
  ``class_name`` (one name per detection), ``num_detections`` (``MapObjectList.to_serializable``);
- ScanNet instance annotations: ``<scene>_vh_clean_2.ply`` (mesh vertices), ``<scene>.aggregation.json``
  (``segGroups``: objectId, label, segments) and ``<scene>_vh_clean_2.0.010000.segs.json``
  (``segIndices``: one segment id per vertex), read by ``questmaps.datasets.scannet``;
- a CSV or Parquet table of labelled boxes: ``label, cx, cy, cz, sx, sy, sz`` (centre and full
  sizes in metres), optional ``yaw`` (radians about +z), ``room_id``, ``level``.

Every malformed input raises one ``InputError`` naming the file.
"""

from __future__ import annotations

import gzip
import io
import json
import pickle
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd

from questmaps.embed import TextEmbedder
from questmaps.errors import InputError
from questmaps.objects.boxes import OrientedBox, box_from_corners
from questmaps.objects.records import ObjectRecords, make_records

BOX_COLUMNS_REQUIRED = ("label", "cx", "cy", "cz", "sx", "sy", "sz")


# --- ConceptGraphs --------------------------------------------------------------------------

class _Opaque:
    """Stands in for any class a ConceptGraphs pickle names outside numpy / builtins (its hydra
    config, tensors' wrappers): constructing, setting state and item access do nothing."""

    def __init__(self, *args, **kwargs) -> None:
        pass

    def __setstate__(self, state) -> None:
        pass

    def __setitem__(self, key, value) -> None:
        pass

    def append(self, value) -> None:
        pass

    def extend(self, values) -> None:
        pass


_ALLOWED_GLOBALS = {
    ("builtins", n) for n in ("set", "frozenset", "slice", "complex", "range", "bytearray", "list", "dict", "tuple")
} | {
    (mod, n)
    for mod in ("numpy.core.multiarray", "numpy._core.multiarray")
    for n in ("_reconstruct", "scalar")
} | {("numpy", "ndarray"), ("numpy", "dtype"), ("collections", "OrderedDict"), ("numpy", "float32"),
     ("numpy", "float64"), ("numpy", "int64"), ("numpy", "int32")}


class _DataUnpickler(pickle.Unpickler):
    """Resolves only numpy arrays and plain containers; every other global becomes ``_Opaque``,
    so the pickle cannot reach ``os.system`` or any other callable."""

    def persistent_load(self, pid):  # torch tensors (e.g. an old map's text_ft) load as stand-ins
        return _Opaque()

    def find_class(self, module: str, name: str):
        if (module, name) in _ALLOWED_GLOBALS:
            return super().find_class(module, name)
        return _Opaque


def _load_cg_pickle(path: Path) -> dict:
    try:
        with gzip.open(path, "rb") as fh:
            raw = fh.read()
    except (OSError, EOFError) as exc:
        raise InputError(f"not a gzip file ({str(exc)[:80]})", path) from None
    try:
        data = _DataUnpickler(io.BytesIO(raw)).load()
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a malformed file
        raise InputError(f"not a ConceptGraphs map pickle ({type(exc).__name__}: {str(exc)[:80]})", path) from None
    if not isinstance(data, dict) or not isinstance(data.get("objects"), list):
        raise InputError("a ConceptGraphs map is a dict with an 'objects' list", path)
    return data


def _cg_caption(obj: dict) -> str:
    names = obj.get("class_name", "")
    if isinstance(names, str):
        return names
    votes = Counter(str(n) for n in names if isinstance(n, str) and n)
    return votes.most_common(1)[0][0] if votes else ""


def read_conceptgraphs_map(
    path: str | Path, *, text_embedder: TextEmbedder | None = None, min_detections: int = 0
) -> ObjectRecords:
    """Objects of a ConceptGraphs ``pcd_saves/*.pkl.gz``.

    WARNING: the file is a Python pickle, and pickles can run code when loaded. This reader
    resolves only numpy arrays and plain containers (everything else becomes an inert stand-in),
    which closes the usual routes, but open only maps from people you trust.

    Embeddings are the objects' ``clip_ft`` (re-normalised), or, with ``text_embedder``, that
    embedder's encoding of each object's caption (the majority of its ``class_name`` votes).
    Objects with fewer than ``min_detections`` detections are left out.
    """
    path = Path(path)
    data = _load_cg_pickle(path)
    captions, feats, boxes, points, dets = [], [], [], [], []
    for k, obj in enumerate(data["objects"]):
        if not isinstance(obj, dict):
            raise InputError(f"object {k} is not a dict", path)
        missing = [key for key in ("pcd_np", "bbox_np", "clip_ft") if key not in obj]
        if missing:
            raise InputError(f"object {k} lacks {', '.join(missing)}", path)
        pts = np.asarray(obj["pcd_np"], np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or not np.isfinite(pts).all():
            raise InputError(f"object {k}: pcd_np must be finite (n >= 1, 3), got shape {pts.shape}", path)
        n_det = int(obj.get("num_detections", 1))
        if n_det < min_detections:
            continue
        try:
            box = box_from_corners(np.asarray(obj["bbox_np"], np.float64))
        except InputError as exc:
            raise InputError(f"object {k}: bbox_np: {exc}", path) from None
        feat = np.asarray(obj["clip_ft"], np.float32).reshape(-1)
        norm = float(np.linalg.norm(feat))
        if not np.isfinite(norm) or norm < 1e-12:
            raise InputError(f"object {k}: clip_ft is zero or not finite", path)
        if feats and feat.shape != feats[0].shape:
            raise InputError(f"object {k}: clip_ft has width {feat.shape[0]}, earlier ones {feats[0].shape[0]}", path)
        captions.append(_cg_caption(obj))
        feats.append(feat / norm)
        boxes.append(box)
        points.append(pts.astype(np.float32))
        dets.append(n_det)
    if text_embedder is not None:
        emb = text_embedder.encode(captions) if captions else np.zeros((0, text_embedder.dim), np.float32)
        dim = text_embedder.dim
    else:
        dim = feats[0].shape[0] if feats else 1
        emb = np.stack(feats) if feats else np.zeros((0, dim), np.float32)
    return make_records(
        captions=captions, embeddings=emb, boxes=boxes, detections=dets, points=points, dim=dim,
        centroids=np.array([p.mean(axis=0) for p in points]) if points else None,
    )


# --- ScanNet --------------------------------------------------------------------------------

def _read_json(path: Path) -> dict:
    """A JSON object from ``path`` (``InputError`` naming it when missing or malformed)."""
    if not path.is_file():
        raise InputError("file not found", path)
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not valid JSON ({str(exc)[:80]})", path) from None
    if not isinstance(data, dict):
        raise InputError("expected a JSON object", path)
    return data


def read_scannet_instances(
    root: str | Path, scene: str, *, text_embedder: TextEmbedder, with_points: bool = True
) -> ObjectRecords:
    """The annotated instances of one ScanNet scan as objects.

    ``questmaps.datasets.scannet.load_scannet_scene`` reads the mesh, axis alignment, labels and
    boxes (structure left out; categories mapped to mpcat40 when the label table is there); each
    box becomes an object captioned by its category (embedded with ``text_embedder``) with, when
    ``with_points``, the axis-aligned mesh vertices of its segments. A scan without aggregation
    gives no objects.
    """
    from questmaps.datasets.scannet import load_scannet_scene, scannet_scene_dir

    scn = load_scannet_scene(root, scene)
    objs = scn.objects
    points = None
    if with_points and objs:
        d = scannet_scene_dir(root, scene)
        segs_path = d / f"{scene}_vh_clean_2.0.010000.segs.json"
        agg_path = next(p for p in (d / f"{scene}.aggregation.json", d / f"{scene}_vh_clean.aggregation.json")
                        if p.is_file())
        seg = np.asarray(_read_json(segs_path)["segIndices"], np.int64)
        by_id = {int(g.get("objectId", i)): np.asarray(g["segments"], np.int64)
                 for i, g in enumerate(_read_json(agg_path)["segGroups"])}
        points = [scn.points[np.isin(seg, by_id[o.object_id])] for o in objs]
    captions = [o.category for o in objs]
    boxes = [OrientedBox.from_half_extents(o.center, o.rotation, o.half_extents) for o in objs]
    emb = text_embedder.encode(captions) if captions else np.zeros((0, text_embedder.dim), np.float32)
    return make_records(
        captions=captions, embeddings=emb, boxes=boxes, points=points, dim=text_embedder.dim,
        source_ids=[o.object_id for o in objs],
        centroids=np.array([p.mean(axis=0) for p in points]) if points else None,
    )


# --- labelled boxes -------------------------------------------------------------------------

def read_box_table(path: str | Path, *, text_embedder: TextEmbedder) -> ObjectRecords:
    """Labelled boxes from a CSV or Parquet file (columns in the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("box table not found", path)
    try:
        frame = pd.read_parquet(path) if path.suffix.lower() in (".parquet", ".pq") else pd.read_csv(path)
    except Exception as exc:  # noqa: BLE001 - pandas raises many types for unreadable files
        raise InputError(f"not a readable box table ({type(exc).__name__}: {str(exc)[:80]})", path) from None
    missing = [c for c in BOX_COLUMNS_REQUIRED if c not in frame.columns]
    if missing:
        raise InputError(f"box table lacks column(s) {', '.join(missing)} (needs {', '.join(BOX_COLUMNS_REQUIRED)})", path)
    num_cols = ["cx", "cy", "cz", "sx", "sy", "sz"] + (["yaw"] if "yaw" in frame.columns else [])
    try:
        nums = frame[num_cols].to_numpy(np.float64)
    except (TypeError, ValueError):
        raise InputError(f"box table columns {', '.join(num_cols)} must be numbers", path) from None
    bad = ~np.isfinite(nums).all(axis=1)
    if bad.any():
        raise InputError(f"{int(bad.sum())} box row(s) hold empty or non-finite numbers (first row {int(np.argmax(bad))})", path)
    if (nums[:, 3:6] <= 0).any():
        row = int(np.argmax((nums[:, 3:6] <= 0).any(axis=1)))
        raise InputError(f"box sizes must be positive (row {row})", path)
    labels = frame["label"]
    if labels.isna().any():
        raise InputError(f"box row {int(np.argmax(labels.isna().to_numpy()))} has no label", path)
    captions = [str(s) for s in labels]
    yaw = nums[:, 6] if nums.shape[1] > 6 else np.zeros(len(nums))
    boxes = [OrientedBox.from_yaw(r[0:3], r[3:6], y) for r, y in zip(nums, yaw)]
    ints = {}
    for col in ("room_id", "level"):
        if col in frame.columns:
            vals = pd.to_numeric(frame[col], errors="coerce")
            if vals.isna().any() or (vals % 1 != 0).any():
                raise InputError(f"column {col!r} must hold integers", path)
            ints[col] = vals.to_numpy(np.int64)
    emb = text_embedder.encode(captions) if captions else np.zeros((0, text_embedder.dim), np.float32)
    return make_records(captions=captions, embeddings=emb, boxes=boxes, room_ids=ints.get("room_id"),
                        levels=ints.get("level"), dim=text_embedder.dim)
