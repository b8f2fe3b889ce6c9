"""Object records on their way into the objects table, and the table's box and point files.

Every source of objects (the RGB-D fusion, a ConceptGraphs map, ScanNet annotations, a table of
boxes) produces ``ObjectRecords``; ``write_object_records`` writes them as an objects table
(``questmaps.objects.table``) with these extra columns::

    obb_center   fixed_size_list<float32>[3]   oriented box centre, world metres
    obb_axes     fixed_size_list<float32>[9]   row-major 3x3 rotation; column k = box axis k (world)
    obb_extent   fixed_size_list<float32>[3]   full side lengths (m) along those axes
    n_points     int32                         points of the object (0 when it has none)
    detections   int32                         detections fused into it (1 for annotations)
    source_id    int32                         majority instance id of its masks (-1: unknown)

and, when the objects have points, ``object_points.npz`` (no pickles): ``object_id`` int32 (n,),
``offsets`` int64 (n + 1,), ``points`` float32 (P, 3) world metres; object k's points are
``points[offsets[k]:offsets[k + 1]]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from questmaps.errors import InputError
from questmaps.io.atomic import atomic_path
from questmaps.objects.boxes import OrientedBox
from questmaps.objects.table import ObjectsTable, write_objects_table

BOX_COLUMNS = ("obb_center", "obb_axes", "obb_extent")
POINTS_NAME = "object_points.npz"


@dataclass(frozen=True)
class ObjectRecords:
    """n objects in memory, in table order.

    captions: n strings. embeddings: float32 (n, D) unit rows. boxes: n oriented boxes.
    centroids: float64 (n, 3) world metres. detections, source_ids, room_ids: int (n,);
    levels: int (n,). points: n float32 (m_k, 3) arrays, or None when the source has no points.
    """

    captions: list[str]
    embeddings: np.ndarray
    boxes: list[OrientedBox]
    centroids: np.ndarray
    detections: np.ndarray
    source_ids: np.ndarray
    room_ids: np.ndarray
    levels: np.ndarray
    points: list[np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self.captions)


def make_records(
    *,
    captions: list[str],
    embeddings: np.ndarray,
    boxes: list[OrientedBox],
    centroids: np.ndarray | None = None,
    detections=None,
    source_ids=None,
    room_ids=None,
    levels=None,
    points: list[np.ndarray] | None = None,
    dim: int | None = None,
) -> ObjectRecords:
    """``ObjectRecords`` with defaults: centroids = box centres, 1 detection, no source, no room."""
    n = len(captions)
    emb = np.asarray(embeddings, np.float32)
    emb = emb.reshape(n, -1) if n else np.zeros((0, dim or (emb.shape[-1] if emb.ndim == 2 else 1)), np.float32)
    cent = (np.stack([b.center for b in boxes]) if n else np.zeros((0, 3))) if centroids is None else centroids

    def ints(v, fill):
        return np.full(n, fill, np.int64) if v is None else np.asarray(v, np.int64).reshape(n)

    return ObjectRecords(
        captions=list(captions), embeddings=emb, boxes=list(boxes),
        centroids=np.asarray(cent, np.float64).reshape(n, 3), detections=ints(detections, 1),
        source_ids=ints(source_ids, -1), room_ids=ints(room_ids, -1), levels=ints(levels, 0),
        points=None if points is None else [np.asarray(p, np.float32).reshape(-1, 3) for p in points],
    )


def _fixed(values: np.ndarray, width: int) -> pa.FixedSizeListArray:
    flat = np.asarray(values, np.float32).reshape(-1)
    return pa.FixedSizeListArray.from_arrays(pa.array(flat, pa.float32()), width)


def write_object_records(
    records: ObjectRecords, path: str | Path, *, embedder: str, points_path: str | Path | None = None
) -> Path:
    """Write ``records`` as an objects table at ``path`` (object ids 0..n-1); returns ``path``.

    points_path: where to write the object points (default: ``object_points.npz`` next to
    ``path``); nothing is written when the records have no points.
    """
    path = Path(path)
    n = len(records)
    boxes = records.boxes
    extra = {
        "obb_center": _fixed(np.array([b.center for b in boxes]).reshape(n, 3), 3),
        "obb_axes": _fixed(np.array([b.axes for b in boxes]).reshape(n, 9), 9),
        "obb_extent": _fixed(np.array([b.extent for b in boxes]).reshape(n, 3), 3),
        "n_points": pa.array(
            [0] * n if records.points is None else [len(p) for p in records.points], pa.int32()
        ),
        "detections": pa.array(records.detections, pa.int32()),
        "source_id": pa.array(records.source_ids, pa.int32()),
    }
    ids = np.arange(n, dtype=np.int32)
    if records.points is not None:
        write_object_points(points_path or path.with_name(POINTS_NAME), ids, records.points)
    return write_objects_table(
        path, object_ids=ids, room_ids=records.room_ids, levels=records.levels,
        centroids=records.centroids, captions=records.captions, embeddings=records.embeddings,
        embedder=embedder, extra=extra,
    )


def write_object_points(path: str | Path, object_ids: np.ndarray, points: list[np.ndarray]) -> Path:
    """Write per-object points as ``object_points.npz`` (atomically, no pickles)."""
    path = Path(path)
    if len(object_ids) != len(points):
        raise InputError(f"{len(object_ids)} object ids for {len(points)} point sets", path)
    sizes = np.array([len(p) for p in points], np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    allpts = np.concatenate(points).astype(np.float32) if points else np.zeros((0, 3), np.float32)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, object_id=np.asarray(object_ids, np.int32), offsets=offsets, points=allpts)
    return path


def read_object_points(path: str | Path) -> dict[int, np.ndarray]:
    """{object_id: float32 (m, 3) world points} from an ``object_points.npz``; ``InputError`` if malformed."""
    path = Path(path)
    if not path.is_file():
        raise InputError("object points file not found", path)
    try:
        with np.load(path, allow_pickle=False) as z:
            ids, offsets, pts = z["object_id"], z["offsets"], z["points"]
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"not an object points file ({str(exc)[:100]})", path) from None
    if pts.ndim != 2 or pts.shape[1] != 3 or offsets.shape != (len(ids) + 1,):
        raise InputError(f"malformed object points: points {pts.shape}, offsets {offsets.shape}, ids {ids.shape}", path)
    if offsets[0] != 0 or offsets[-1] != len(pts) or np.any(np.diff(offsets) < 0):
        raise InputError("object point offsets do not cover the points in order", path)
    return {int(i): pts[offsets[k]:offsets[k + 1]] for k, i in enumerate(ids)}


def table_boxes(table: ObjectsTable) -> list[OrientedBox] | None:
    """The oriented boxes of an objects table's rows, or None when it has no box columns."""
    frame = table.frame
    if not all(c in frame.columns for c in BOX_COLUMNS):
        return None
    return [
        OrientedBox(
            center=np.asarray(c, np.float64).reshape(3),
            axes=np.asarray(a, np.float64).reshape(3, 3),
            extent=np.asarray(e, np.float64).reshape(3),
        )
        for c, a, e in zip(frame["obb_center"], frame["obb_axes"], frame["obb_extent"])
    ]
