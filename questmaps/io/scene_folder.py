"""The scene folder format (schema version ``SCENE_SCHEMA_VERSION``).

::

    <scene_dir>/
      scene.json            schema_version, scene_id, units "m", up "z", levels, meta
      points.npz            points float32 (N, 3) metres; colors uint8 (N, 3) optional
      rooms.parquet         room_id int32, level int16, label string, polygon_wkt string, area_m2 float32
      transitions.parquet   transition_id int32, level int16, polygon_wkt string, room_a int32,
                            room_b int32, kind string, has_lintel bool
      objects.parquet       object_id int32, room_id int32, level int16, category string,
                            center fixed_size_list<float32>[3], rotation fixed_size_list<float32>[9]
                            (row-major 3x3), half_extents fixed_size_list<float32>[3]
      frames/               optional posed RGB-D frames (see questmaps.objects)

The GT tables are optional (a bare scan has only scene.json and points.npz). A whole folder is
written under a temporary name and renamed.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from shapely import wkt
from shapely.geometry import Polygon

from questmaps.errors import InputError
from questmaps.io.atomic import atomic_dir
from questmaps.io.schema import TRANSITION_FIELDS, read_versioned_json, transition_columns
from questmaps.scene import Level, ObjectGT, RoomGT, Scene, TransitionGT

SCENE_SCHEMA_VERSION = "1.0"

ROOMS_SCHEMA = pa.schema(
    [
        ("room_id", pa.int32()),
        ("level", pa.int16()),
        ("label", pa.string()),
        ("polygon_wkt", pa.string()),
        ("area_m2", pa.float32()),
    ]
)
TRANSITIONS_SCHEMA = pa.schema(
    [*TRANSITION_FIELDS, ("kind", pa.string()), ("has_lintel", pa.bool_())]
)
OBJECTS_SCHEMA = pa.schema(
    [
        ("object_id", pa.int32()),
        ("room_id", pa.int32()),
        ("level", pa.int16()),
        ("category", pa.string()),
        ("center", pa.list_(pa.float32(), 3)),
        ("rotation", pa.list_(pa.float32(), 9)),
        ("half_extents", pa.list_(pa.float32(), 3)),
    ]
)


def _fixed_list(values: np.ndarray, width: int) -> pa.FixedSizeListArray:
    flat = pa.array(np.asarray(values, dtype=np.float32).reshape(-1), type=pa.float32())
    return pa.FixedSizeListArray.from_arrays(flat, width)


def fixed_list_to_numpy(column: pa.ChunkedArray | pa.Array, width: int) -> np.ndarray:
    """A fixed-size list<float32> column as a float32 (n, width) array."""
    if isinstance(column, pa.ChunkedArray):
        column = column.combine_chunks()
    if len(column) == 0:
        return np.zeros((0, width), np.float32)
    return np.asarray(column.flatten().to_numpy(zero_copy_only=False), np.float32).reshape(-1, width)


def rooms_table(rooms: list[RoomGT]) -> pa.Table:
    return pa.table(
        {
            "room_id": pa.array([r.room_id for r in rooms], pa.int32()),
            "level": pa.array([r.level for r in rooms], pa.int16()),
            "label": pa.array([r.label for r in rooms], pa.string()),
            "polygon_wkt": pa.array([r.polygon.wkt for r in rooms], pa.string()),
            "area_m2": pa.array([r.polygon.area for r in rooms], pa.float32()),
        },
        schema=ROOMS_SCHEMA,
    )


def transitions_table(transitions: list[TransitionGT]) -> pa.Table:
    t = transitions
    return pa.table(
        {
            **transition_columns(t),
            "kind": pa.array([x.kind for x in t], pa.string()),
            "has_lintel": pa.array([x.has_lintel for x in t], pa.bool_()),
        },
        schema=TRANSITIONS_SCHEMA,
    )


def objects_table(objects: list[ObjectGT]) -> pa.Table:
    o = objects
    n = len(o)
    return pa.table(
        {
            "object_id": pa.array([x.object_id for x in o], pa.int32()),
            "room_id": pa.array([x.room_id for x in o], pa.int32()),
            "level": pa.array([x.level for x in o], pa.int16()),
            "category": pa.array([x.category for x in o], pa.string()),
            "center": _fixed_list(np.array([x.center for x in o]).reshape(n, 3), 3),
            "rotation": _fixed_list(np.array([x.rotation for x in o]).reshape(n, 9), 9),
            "half_extents": _fixed_list(np.array([x.half_extents for x in o]).reshape(n, 3), 3),
        },
        schema=OBJECTS_SCHEMA,
    )


def _poly(text: str, where: Path) -> Polygon:
    try:
        geom = wkt.loads(text)
    except Exception as exc:  # noqa: BLE001 - shapely raises several types for bad WKT
        raise InputError(f"bad polygon WKT ({exc})", where) from None
    if not isinstance(geom, Polygon):
        raise InputError(f"expected a POLYGON, got {geom.geom_type}", where)
    return geom


def _read_points_npz(pts_path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    if not pts_path.is_file():
        raise InputError("missing points.npz", pts_path.parent)
    try:
        with np.load(pts_path, allow_pickle=False) as z:
            points = z["points"].astype(np.float32, copy=False)
            colors = z["colors"] if "colors" in z.files else None
    except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(f"unreadable points ({exc.__class__.__name__}: {exc})", pts_path) from None
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must be (N, 3), got {points.shape}", pts_path)
    if colors is not None and colors.shape != points.shape:
        raise InputError(f"colors {colors.shape} do not match points {points.shape}", pts_path)
    return points, colors


def _read_table(path: Path, schema: pa.Schema) -> pa.Table:
    """A GT table, checked for the columns of ``schema``."""
    try:
        table = pq.read_table(path)
    except (pa.ArrowException, OSError) as exc:
        raise InputError(f"unreadable Parquet ({exc.__class__.__name__})", path) from None
    missing = [n for n in schema.names if n not in table.column_names]
    if missing:
        raise InputError(f"missing columns {missing}", path)
    return table


def write_scene(scene: Scene, path: str | Path) -> Path:
    """Write ``scene`` as a scene folder at ``path`` (atomically). Returns ``path``."""
    path = Path(path)
    with atomic_dir(path) as tmp:
        arrays = {"points": np.ascontiguousarray(scene.points, np.float32)}
        if scene.colors is not None:
            arrays["colors"] = np.ascontiguousarray(scene.colors, np.uint8)
        np.savez(tmp / "points.npz", **arrays)
        pq.write_table(rooms_table(scene.rooms), tmp / "rooms.parquet")
        pq.write_table(transitions_table(scene.transitions), tmp / "transitions.parquet")
        pq.write_table(objects_table(scene.objects), tmp / "objects.parquet")
        doc = {
            "schema_version": SCENE_SCHEMA_VERSION,
            "scene_id": scene.scene_id,
            "units": "m",
            "up": "z",
            "num_points": len(scene.points),
            "levels": [
                {"index": lv.index, "floor_z": lv.floor_z, "ceiling_z": lv.ceiling_z}
                for lv in scene.levels
            ],
            "meta": scene.meta,
        }
        (tmp / "scene.json").write_text(json.dumps(doc, indent=2, sort_keys=True))
    return path


def is_scene_folder(path: str | Path) -> bool:
    return (Path(path) / "scene.json").is_file()


def read_scene(path: str | Path, *, load_points: bool = True) -> Scene:
    """Read a scene folder. Raises ``InputError`` naming the file on any problem."""
    path = Path(path)
    meta_path = path / "scene.json"
    if not meta_path.is_file():
        raise InputError("not a scene folder (no scene.json)", path)
    doc = read_versioned_json(meta_path, version=SCENE_SCHEMA_VERSION, what="scene")
    if "scene_id" not in doc:
        raise InputError("no scene_id", meta_path)
    try:
        levels = [
            Level(int(d["index"]), float(d["floor_z"]), None if d.get("ceiling_z") is None
                  else float(d["ceiling_z"]))
            for d in doc.get("levels", [])
        ]
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"bad levels entry ({exc.__class__.__name__}: {exc})", meta_path) from None
    if load_points:
        points, colors = _read_points_npz(path / "points.npz")
    else:
        points, colors = np.zeros((0, 3), np.float32), None

    rooms: list[RoomGT] = []
    transitions: list[TransitionGT] = []
    objects: list[ObjectGT] = []
    rp = path / "rooms.parquet"
    if rp.is_file():
        t = _read_table(rp, ROOMS_SCHEMA).to_pylist()
        rooms = [RoomGT(r["room_id"], r["level"], r["label"], _poly(r["polygon_wkt"], rp)) for r in t]
    tp = path / "transitions.parquet"
    if tp.is_file():
        t = _read_table(tp, TRANSITIONS_SCHEMA).to_pylist()
        transitions = [
            TransitionGT(
                r["transition_id"], r["level"], _poly(r["polygon_wkt"], tp), r["room_a"],
                r["room_b"], r["kind"], r["has_lintel"],
            )
            for r in t
        ]
    op = path / "objects.parquet"
    if op.is_file():
        t = _read_table(op, OBJECTS_SCHEMA)
        centers = fixed_list_to_numpy(t["center"], 3)
        rots = fixed_list_to_numpy(t["rotation"], 9).reshape(-1, 3, 3)
        halves = fixed_list_to_numpy(t["half_extents"], 3)
        cols = t.select(["object_id", "room_id", "level", "category"]).to_pylist()
        objects = [
            ObjectGT(c["object_id"], c["room_id"], c["level"], c["category"], centers[i], rots[i], halves[i])
            for i, c in enumerate(cols)
        ]
    return Scene(
        scene_id=str(doc["scene_id"]),
        points=points,
        colors=colors,
        levels=levels,
        rooms=rooms,
        transitions=transitions,
        objects=objects,
        meta=doc.get("meta", {}),
    )
