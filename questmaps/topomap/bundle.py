"""The map bundle: what ``questmaps map`` writes and ``questmaps query`` reads (schema ``1.0``).

::

    <bundle>/
      bundle.json          schema_version, scene_id, units "m", up "z", levels, embedder {name,
                           dim},
                           segmenter, labeler, counts, timings_s, notes, source
      rooms.parquet        room_id int32, level int16, label string, label_score float32 (NaN: no
                           label), area_m2 float32, polygon_wkt string (world XY metres),
                           seg_score float32, num_objects int32,
                           embedding fixed_size_list<float32>[D] (null: no objects, no embedding)
      transitions.parquet  transition_id int32, level int16, polygon_wkt string, room_a int32 (null:
                           none), room_b int32 (null: none), score float32
      objects.parquet      the objects table of ``questmaps.objects.table`` (object_id, room_id,
                           level, centroid, caption, embedding [D]) with each object's room
      graph.json           networkx node-link graph: levels > rooms > objects, rooms <-> rooms
                           through transitions (see ``questmaps.topomap.graph.build_graph``)
      rooms.geojson        rooms and transitions as GeoJSON polygons (world XY metres, no CRS)
      raster/level_<k>.npz + .json   the level's {D, O_ceiling, O_floor} and grid metadata
      points.npz           a voxel-downsampled copy of the cloud: points float32 (M, 3) metres,
                           room_id int32 (M,) (-1 outside rooms), colors uint8 (M, 3) optional
      overview.png, rooms.ply   pictures (written by the caller through ``figures``)

The embedding dimension D and embedding space are recorded in bundle.json (``embedder.dim`` 0 and
name "" when no embedder ran, e.g. a point cloud mapped without objects). A reader refuses another
major schema version with ``BundleError``.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import shapely
from shapely import wkt
from shapely.errors import ShapelyError
from shapely.geometry import Polygon, mapping

from questmaps.errors import BundleError, InputError
from questmaps.io.atomic import atomic_dir
from questmaps.io.scene_folder import fixed_list_to_numpy
from questmaps.io.schema import (
    TRANSITION_FIELDS,
    read_parquet,
    read_versioned_json,
    transition_columns,
)
from questmaps.objects.table import read_objects_table, write_objects_table
from questmaps.raster.grid import load_raster, save_raster
from questmaps.scene import Level
from questmaps.topomap.graph import build_graph
from questmaps.topomap.records import MapBundle, MapRoom, MapTransition

BUNDLE_SCHEMA_VERSION = "1.0"

TRANSITIONS_SCHEMA = pa.schema([*TRANSITION_FIELDS, ("score", pa.float32())])


def rooms_schema(dim: int) -> pa.Schema:
    """The rooms.parquet schema for embeddings of width ``dim`` (0: a null list column)."""
    emb = pa.list_(pa.float32(), dim) if dim > 0 else pa.list_(pa.float32())
    return pa.schema(
        [
            ("room_id", pa.int32()),
            ("level", pa.int16()),
            ("label", pa.string()),
            ("label_score", pa.float32()),
            ("area_m2", pa.float32()),
            ("polygon_wkt", pa.string()),
            ("seg_score", pa.float32()),
            ("num_objects", pa.int32()),
            ("embedding", emb),
        ]
    )


def _rooms_table(rooms: list[MapRoom], dim: int) -> pa.Table:
    n = len(rooms)
    if dim > 0:
        has = np.array([r.embedding is not None for r in rooms], bool)
        emb = np.zeros((n, dim), np.float32)
        for i, r in enumerate(rooms):
            if r.embedding is not None:
                if np.shape(r.embedding) != (dim,):
                    raise ValueError(
                        f"room {r.room_id} embedding has shape {np.shape(r.embedding)}, "
                        f"expected ({dim},)"
                    )
                emb[i] = r.embedding
        emb_col = pa.FixedSizeListArray.from_arrays(
            pa.array(emb.reshape(-1), pa.float32()), dim, mask=pa.array(~has, pa.bool_())
        )
    else:
        emb_col = pa.array([None] * n, pa.list_(pa.float32()))
    return pa.table(
        {
            "room_id": pa.array([r.room_id for r in rooms], pa.int32()),
            "level": pa.array([r.level for r in rooms], pa.int16()),
            "label": pa.array([r.label for r in rooms], pa.string()),
            "label_score": pa.array([r.label_score for r in rooms], pa.float32()),
            "area_m2": pa.array([r.area_m2 for r in rooms], pa.float32()),
            "polygon_wkt": pa.array([r.polygon.wkt for r in rooms], pa.string()),
            "seg_score": pa.array([r.seg_score for r in rooms], pa.float32()),
            "num_objects": pa.array([r.num_objects for r in rooms], pa.int32()),
            "embedding": emb_col,
        },
        schema=rooms_schema(dim),
    )


def _transitions_table(transitions: list[MapTransition]) -> pa.Table:
    t = transitions
    return pa.table(
        {**transition_columns(t), "score": pa.array([x.score for x in t], pa.float32())},
        schema=TRANSITIONS_SCHEMA,
    )


def _geometry(polygon) -> dict:
    """``shapely.geometry.mapping(polygon)`` (rings as lists, which JSON writes alike), read from
    the coordinate arrays at once: a room whose mask has many small holes has thousands of rings,
    which ``mapping`` walks point by point."""
    if not isinstance(polygon, Polygon) or polygon.is_empty or polygon.has_z:
        return mapping(polygon)
    rings = shapely.get_rings(polygon)
    coords, which = shapely.get_coordinates(rings, return_index=True)
    cuts = np.flatnonzero(np.diff(which)) + 1
    return {"type": "Polygon", "coordinates": [c.tolist() for c in np.split(coords, cuts)]}


def geojson(bundle: MapBundle) -> dict:
    """Rooms and transitions as a GeoJSON FeatureCollection (coordinates in world XY metres)."""
    feats = [
        {
            "type": "Feature",
            "geometry": _geometry(r.polygon),
            "properties": {
                "feature_type": "room",
                "room_id": r.room_id,
                "level": r.level,
                "label": r.label,
                "label_score": None if np.isnan(r.label_score) else r.label_score,
                "area_m2": round(r.area_m2, 3),
                "num_objects": r.num_objects,
            },
        }
        for r in bundle.rooms
    ]
    feats += [
        {
            "type": "Feature",
            "geometry": _geometry(t.polygon),
            "properties": {
                "feature_type": "transition",
                "transition_id": t.transition_id,
                "level": t.level,
                "room_a": t.room_a,
                "room_b": t.room_b,
            },
        }
        for t in bundle.transitions
    ]
    return {"type": "FeatureCollection", "name": bundle.scene_id, "features": feats}


def _savez_fast(path: Path, arrays: dict[str, np.ndarray], *, stored: tuple[str, ...] = ()) -> None:
    """``np.savez_compressed`` at deflate level 1: read back by ``np.load`` as any .npz, written
    several times faster than at zlib's default level, for a file a few percent larger. Arrays
    named in ``stored`` go in uncompressed: float coordinates shrink by little (the office floor's
    9.2 MB of points by 13 %, for 0.3 s of CPU), room ids and colours by much more."""
    import time
    import zipfile

    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for name, arr in arrays.items():
            member = f"{name}.npy"
            if name in stored:
                member = zipfile.ZipInfo(member, date_time=time.localtime()[:6])
                member.compress_type = zipfile.ZIP_STORED
            with zf.open(member, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(arr), allow_pickle=False)


def write_bundle(
    bundle: MapBundle, path: str | Path, *, figures: Callable[[MapBundle, Path], None] | None = None
) -> Path:
    """Write ``bundle`` as a bundle folder at ``path``, atomically (the folder appears at once).

    figures: called with the bundle and the temporary folder to add pictures before the rename.
    """

    path = Path(path)
    dim = bundle.embedding_dim
    with atomic_dir(path) as tmp:
        pq.write_table(_rooms_table(bundle.rooms, dim), tmp / "rooms.parquet")
        pq.write_table(_transitions_table(bundle.transitions), tmp / "transitions.parquet")
        obj = bundle.objects
        write_objects_table(
            tmp / "objects.parquet",
            object_ids=obj.frame["object_id"].to_numpy(),
            room_ids=obj.frame["room_id"].to_numpy(),
            levels=obj.frame["level"].to_numpy(),
            centroids=obj.centroids,
            captions=[str(c) for c in obj.frame["caption"]],
            embeddings=obj.embeddings,
            embedder=obj.embedder,
        )
        graph = build_graph(bundle)
        import networkx as nx

        (tmp / "graph.json").write_text(
            json.dumps(nx.node_link_data(graph, edges="edges"), indent=1)
        )
        (tmp / "rooms.geojson").write_text(json.dumps(geojson(bundle)))
        for r in bundle.rasters:
            save_raster(r, tmp / "raster" / f"level_{r.level}.npz")
        if bundle.points is not None:
            arrays = {
                "points": np.asarray(bundle.points, np.float32),
                "room_id": np.asarray(bundle.point_rooms, np.int32),
            }
            if bundle.point_colors is not None:
                arrays["colors"] = np.asarray(bundle.point_colors, np.uint8)
            _savez_fast(tmp / "points.npz", arrays, stored=("points",))
        doc = {
            "schema_version": BUNDLE_SCHEMA_VERSION,
            "scene_id": bundle.scene_id,
            "units": "m",
            "up": "z",
            "levels": [
                {"index": lv.index, "floor_z": lv.floor_z, "ceiling_z": lv.ceiling_z}
                for lv in bundle.levels
            ],
            "embedder": {"name": bundle.embedder, "dim": dim},
            "counts": {
                "rooms": len(bundle.rooms),
                "transitions": len(bundle.transitions),
                "objects": len(bundle.objects),
                "rooms_with_embedding": sum(r.embedding is not None for r in bundle.rooms),
            },
            "rasters": [f"raster/level_{r.level}.npz" for r in bundle.rasters],
            **bundle.meta,
        }
        (tmp / "bundle.json").write_text(json.dumps(doc, indent=2, default=_json_default))
        if figures is not None:
            figures(bundle, tmp)
    return path


def _json_default(value):
    if isinstance(value, (np.integer, np.floating)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def read_bundle_meta(path: str | Path) -> dict:
    """bundle.json of the bundle at ``path``, after the schema check (``BundleError`` otherwise)."""
    path = Path(path)
    if not path.is_dir():
        raise BundleError("no map bundle here (run `questmaps map` first)", path)
    meta_path = path / "bundle.json"
    if not meta_path.is_file():
        raise BundleError("not a map bundle (no bundle.json)", path)
    doc = read_versioned_json(meta_path, version=BUNDLE_SCHEMA_VERSION, what="bundle", error=BundleError,
                              hint="; rebuild it with `questmaps map`")
    for key in ("scene_id", "levels", "embedder"):
        if key not in doc:
            raise BundleError(f"bundle.json lacks {key!r}", meta_path)
    return doc


def _table(path: Path, columns: list[str]) -> pa.Table:
    if not path.is_file():
        raise BundleError("missing from the bundle", path)
    return read_parquet(path, required=columns, what=path.name, error=BundleError)


def _poly(text: str, where: Path) -> Polygon:
    try:
        geom = wkt.loads(text)
    except (ShapelyError, ValueError, TypeError) as exc:  # what shapely raises for bad WKT
        raise BundleError(f"bad polygon WKT ({str(exc)[:80]})", where) from None
    if not isinstance(geom, Polygon):
        raise BundleError(f"expected a POLYGON, got {geom.geom_type}", where)
    return geom


def read_bundle(
    path: str | Path, *, load_rasters: bool = True, load_points: bool = True
) -> MapBundle:
    """Read and check the bundle at ``path``; ``BundleError`` naming the file on any problem."""
    path = Path(path)
    doc = read_bundle_meta(path)
    dim = int(doc["embedder"].get("dim", 0) or 0)
    name = str(doc["embedder"].get("name", "") or "")
    rp = path / "rooms.parquet"
    rt = _table(rp, [f.name for f in rooms_schema(max(dim, 1))])
    etype = rt.schema.field("embedding").type
    if dim > 0 and not (pa.types.is_fixed_size_list(etype) and etype.list_size == dim):
        raise BundleError(f"room embeddings are {etype}, bundle.json says dimension {dim}", rp)
    emb = fixed_list_to_numpy(rt["embedding"].fill_null([0.0] * dim), dim) if dim > 0 else None
    has = (
        rt["embedding"].is_valid().to_numpy(zero_copy_only=False)
        if dim > 0
        else np.zeros(len(rt), bool)
    )
    rooms = [
        MapRoom(
            room_id=int(r["room_id"]),
            level=int(r["level"]),
            polygon=_poly(r["polygon_wkt"], rp),
            label=str(r["label"]),
            label_score=float("nan") if r["label_score"] is None else float(r["label_score"]),
            embedding=emb[i].copy() if has[i] else None,
            seg_score=float(r["seg_score"]),
            num_objects=int(r["num_objects"]),
        )
        for i, r in enumerate(rt.drop_columns(["embedding"]).to_pylist())
    ]
    if len({r.room_id for r in rooms}) != len(rooms):
        raise BundleError("room_id values are not unique", rp)
    tp = path / "transitions.parquet"
    tt = _table(tp, [f.name for f in TRANSITIONS_SCHEMA])
    transitions = [
        MapTransition(
            int(t["transition_id"]),
            int(t["level"]),
            _poly(t["polygon_wkt"], tp),
            t["room_a"],
            t["room_b"],
            float(t["score"]),
        )
        for t in tt.to_pylist()
    ]
    try:
        objects = read_objects_table(path / "objects.parquet")
    except InputError as exc:
        raise BundleError(str(exc)) from None
    if len(objects) and dim > 0 and objects.dim != dim:
        raise BundleError(
            f"object embeddings have dimension {objects.dim}, bundle says {dim}",
            path / "objects.parquet",
        )
    rasters = []
    if load_rasters:
        for rel in doc.get("rasters", []):
            try:
                rasters.append(load_raster(path / rel))
            except InputError as exc:
                raise BundleError(str(exc)) from None
    points = point_rooms = point_colors = None
    pp = path / "points.npz"
    if load_points and pp.is_file():
        with np.load(pp) as z:
            points, point_rooms = z["points"], z["room_id"]
            point_colors = z["colors"] if "colors" in z.files else None
    levels = [
        Level(int(d["index"]), float(d["floor_z"]), d.get("ceiling_z")) for d in doc["levels"]
    ]
    skip = {"schema_version", "scene_id", "units", "up", "levels", "embedder", "counts", "rasters"}
    return MapBundle(
        scene_id=str(doc["scene_id"]),
        levels=levels,
        rooms=rooms,
        transitions=transitions,
        objects=objects,
        rasters=rasters,
        embedder=name,
        embedding_dim=dim,
        points=points,
        point_rooms=point_rooms,
        point_colors=point_colors,
        meta={k: v for k, v in doc.items() if k not in skip},
    )
