"""The objects table: one row per object instance with its room, caption and embedding.

It is the format shared by the room labeler's data, the map bundle and the RGB-D object map::

    object_id  int32                           unique within the table
    room_id    int32                           the room holding the object (-1: none)
    level      int16                           storey index (0 = lowest)
    centroid   fixed_size_list<float32>[3]     world metres, z up
    caption    string                          what the tagger / captioner called it
    embedding  fixed_size_list<float32>[D]     unit-norm embedding, D from the embedder

The schema metadata carries ``embedder`` (e.g. ``minilm-l6-v2``) and ``dim``, so a reader can refuse
embeddings from another space. Extra columns are kept on read (e.g. ``category`` in synthetic GT).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from questmaps.errors import InputError
from questmaps.io.atomic import atomic_path
from questmaps.io.scene_folder import fixed_list_to_numpy
from questmaps.io.schema import read_parquet

OBJECTS_TABLE_VERSION = "1.0"

# Every column but the embedding, whose width D depends on the embedder (see ``objects_schema``).
OBJECTS_SCHEMA = pa.schema(
    [
        ("object_id", pa.int32()),
        ("room_id", pa.int32()),
        ("level", pa.int16()),
        ("centroid", pa.list_(pa.float32(), 3)),
        ("caption", pa.string()),
    ]
)


def objects_schema(dim: int, *, embedder: str = "") -> pa.Schema:
    """The full objects-table schema for embeddings of width ``dim`` (metadata: embedder, dim)."""
    if dim < 1:
        raise InputError(f"embedding dimension must be >= 1, got {dim}")
    schema = OBJECTS_SCHEMA.append(pa.field("embedding", pa.list_(pa.float32(), dim)))
    return schema.with_metadata(
        {"embedder": embedder, "dim": str(dim), "objects_table_version": OBJECTS_TABLE_VERSION}
    )


@dataclass(frozen=True)
class ObjectsTable:
    """An objects table in memory.

    frame: pandas DataFrame, one row per object: object_id, room_id, level, caption, plus any
        extra columns; ``centroid`` is not in it (see ``centroids``).
    centroids: float32 (n, 3) world metres.
    embeddings: float32 (n, D), rows unit-norm.
    embedder: the embedding space's name from the file's metadata ("" when not recorded).
    """

    frame: pd.DataFrame
    centroids: np.ndarray
    embeddings: np.ndarray
    embedder: str

    @property
    def dim(self) -> int:
        return int(self.embeddings.shape[1])

    def __len__(self) -> int:
        return len(self.frame)


def _check_finite(name: str, values: np.ndarray, where: Path | None) -> None:
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        raise InputError(f"{int(bad.sum())} object(s) have NaN/inf in {name} (first row {int(np.argmax(bad))})", where)


def write_objects_table(
    path: str | Path,
    *,
    object_ids: np.ndarray | list[int],
    room_ids: np.ndarray | list[int],
    levels: np.ndarray | list[int],
    centroids: np.ndarray,
    captions: list[str],
    embeddings: np.ndarray,
    embedder: str,
    extra: dict[str, list | pa.Array] | None = None,
) -> Path:
    """Write an objects table to ``path`` (Parquet, atomically). Returns ``path``.

    centroids: float (n, 3) metres; embeddings: float (n, D), stored as given after a unit-norm
    check (rows must have norm 1 +- 1e-3); extra: more columns by name, each of length n (a
    pyarrow array keeps its type, e.g. a fixed-size list).
    Raises ``InputError`` on length mismatches, NaN, duplicate ids or non-unit embeddings.
    """
    path = Path(path)
    n = len(captions)
    centroids = np.asarray(centroids, np.float32).reshape(-1, 3) if n else np.zeros((0, 3), np.float32)
    embeddings = np.asarray(embeddings, np.float32)
    if embeddings.ndim != 2:
        raise InputError(f"embeddings must be (n, D), got shape {embeddings.shape}", path)
    for name, col in (("object_ids", object_ids), ("room_ids", room_ids), ("levels", levels),
                      ("centroids", centroids), ("embeddings", embeddings)):
        if len(col) != n:
            raise InputError(f"{name} has {len(col)} rows, captions has {n}", path)
    _check_finite("centroid", centroids, path)
    _check_finite("embedding", embeddings, path)
    norms = np.linalg.norm(embeddings, axis=1)
    if n and np.abs(norms - 1).max() > 1e-3:
        raise InputError(f"embeddings must be L2-normalised (norms in [{norms.min():.3f}, {norms.max():.3f}])", path)
    ids = np.asarray(object_ids, np.int64)
    if len(np.unique(ids)) != n:
        raise InputError("object_id values are not unique", path)
    dim = embeddings.shape[1]
    cols = {
        "object_id": pa.array(ids, pa.int32()),
        "room_id": pa.array(np.asarray(room_ids, np.int64), pa.int32()),
        "level": pa.array(np.asarray(levels, np.int64), pa.int16()),
        "centroid": pa.FixedSizeListArray.from_arrays(pa.array(centroids.reshape(-1), pa.float32()), 3),
        "caption": pa.array(list(captions), pa.string()),
        "embedding": pa.FixedSizeListArray.from_arrays(pa.array(embeddings.reshape(-1), pa.float32()), dim),
    }
    schema = objects_schema(dim, embedder=embedder)
    table = pa.table(cols, schema=schema)
    for name, values in (extra or {}).items():
        if name in cols:
            raise InputError(f"extra column {name!r} clashes with a standard column", path)
        if len(values) != n:
            raise InputError(f"extra column {name!r} has {len(values)} rows, expected {n}", path)
        column = values if isinstance(values, (pa.Array, pa.ChunkedArray)) else pa.array(list(values))
        table = table.append_column(name, column)
    table = table.replace_schema_metadata(schema.metadata)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return path


def read_objects_table(
    path: str | Path, *, expected_dim: int | None = None, expected_embedder: str | None = None
) -> ObjectsTable:
    """Read and validate an objects table.

    Raises ``InputError`` (naming the file) when it is missing or unreadable, lacks a column, its
    embedding column is not a fixed-size float list, its width differs from ``expected_dim``, its
    recorded embedder differs from ``expected_embedder``, or any centroid/embedding holds NaN.
    """
    path = Path(path)
    table = read_parquet(path, required=[f.name for f in OBJECTS_SCHEMA] + ["embedding"],
                         what="objects table")
    etype = table.schema.field("embedding").type
    if not (pa.types.is_fixed_size_list(etype) and pa.types.is_floating(etype.value_type)):
        raise InputError(f"column 'embedding' must be fixed_size_list<float32>[D], got {etype}", path)
    ctype = table.schema.field("centroid").type
    if not (pa.types.is_fixed_size_list(ctype) and ctype.list_size == 3):
        raise InputError(f"column 'centroid' must be fixed_size_list<float32>[3], got {ctype}", path)
    dim = etype.list_size
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    embedder = meta.get("embedder", "")
    if expected_dim is not None and dim != expected_dim:
        raise InputError(
            f"embeddings have dimension {dim} ({embedder or 'unknown embedder'}), expected {expected_dim}", path
        )
    if expected_embedder is not None and embedder and embedder != expected_embedder:
        raise InputError(f"embeddings come from {embedder!r}, expected {expected_embedder!r}", path)
    if table.column("embedding").null_count or table.column("centroid").null_count:
        raise InputError("null embedding or centroid rows", path)
    embeddings = fixed_list_to_numpy(table.column("embedding"), dim)
    centroids = fixed_list_to_numpy(table.column("centroid"), 3)
    _check_finite("centroid", centroids, path)
    _check_finite("embedding", embeddings, path)
    frame = table.drop_columns(["embedding", "centroid"]).to_pandas()
    return ObjectsTable(frame=frame, centroids=centroids, embeddings=embeddings, embedder=embedder)
