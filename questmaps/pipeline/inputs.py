"""The inputs of ``questmaps.pipeline.map_scene``: the scene and its objects.

Models come from ``questmaps.segment.build_segmenter`` and ``questmaps.label.build_room_labeler``.
Each function turns what the user named (a path) into the typed thing the pipeline needs, or
raises ``InputError`` naming the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from questmaps.errors import InputError
from questmaps.io.scene_folder import fixed_list_to_numpy, is_scene_folder, read_scene
from questmaps.io.schema import read_parquet
from questmaps.objects.table import ObjectsTable, read_objects_table
from questmaps.raster.grid import Raster
from questmaps.scene import Scene
from questmaps.segment.polygons import link_transition
from questmaps.segment.types import Segmentation


def load_scene(path: Path, *, units: str = "auto") -> Scene:
    """A scene folder (with its GT, if any) or a point-cloud file as a ``Scene`` without GT.

    units: of a point-cloud file, ``auto`` | ``m`` | ``mm`` (see ``read_points``)."""
    if not path.exists():
        raise InputError("input not found (expected a point-cloud file or a scene folder)", path)
    if path.is_dir():
        if not is_scene_folder(path):
            raise InputError("folder is not a scene folder (no scene.json)", path)
        scene = read_scene(path)
    else:
        from questmaps.io.pointcloud import read_points

        points, colors = read_points(path, units=units)
        scene = Scene(scene_id=path.stem, points=points, colors=colors)
    if len(scene.points) == 0:
        raise InputError("the scan holds no points", path)
    scene.meta = {**scene.meta, "source": path.name}
    return scene


def segment_rooms(segmenter, raster: Raster) -> Segmentation:
    """``segmenter.segment(raster)``, with doorways the segmenter left unlinked joined to the two
    rooms with most cells next to them (``questmaps.segment.polygons.link_transition``)."""
    seg = segmenter.segment(raster)
    masks = [r.mask for r in seg.rooms]
    ids = [r.room_id for r in seg.rooms]
    for t in seg.transitions:
        if t.room_a is None and t.room_b is None:
            t.room_a, t.room_b = link_transition(t.mask, masks, ids)
    return seg


def _check_space(table: ObjectsTable, labeler, path: Path) -> None:
    if labeler is None:
        return
    if table.dim != labeler.dim or (table.embedder and table.embedder != labeler.embedder_name):
        raise InputError(
            f"object embeddings come from {table.embedder or 'an unnamed embedder'} "
            f"(dim {table.dim}); "
            f"the labeler expects {labeler.embedder_name} (dim {labeler.dim})",
            path,
        )


def load_objects(path: Path, *, labeler, embedder) -> ObjectsTable:
    """An objects table from ``path``: Parquet with ``centroid`` (3 floats, m) and ``caption``, and
    optionally ``embedding`` (else the captions are embedded with the labeler's embedder)."""
    schema = read_parquet(path, what="objects table", schema_only=True)
    if "embedding" in schema.names:
        table = read_objects_table(path)
        _check_space(table, labeler, path)
        return table
    missing = [c for c in ("centroid", "caption") if c not in schema.names]
    if missing:
        raise InputError(f"objects table lacks column(s) {', '.join(missing)}", path)
    raw = pq.read_table(path)
    ctype = raw.schema.field("centroid").type
    if not (pa.types.is_fixed_size_list(ctype) and ctype.list_size == 3):
        raise InputError(
            f"column 'centroid' must be fixed_size_list<float32>[3], got {ctype}", path
        )
    centroids = fixed_list_to_numpy(raw["centroid"], 3)
    if not np.isfinite(centroids).all():
        raise InputError("NaN/inf in column 'centroid'", path)
    captions = [str(c) for c in raw["caption"].to_pylist()]
    n = len(captions)
    ids = raw["object_id"].to_numpy() if "object_id" in raw.column_names else np.arange(n)
    emb = embedder.encode(captions) if n else np.zeros((0, embedder.dim), np.float32)
    frame = pd.DataFrame(
        {
            "object_id": np.asarray(ids, np.int32),
            "room_id": np.full(n, -1, np.int32),
            "level": np.zeros(n, np.int16),
            "caption": captions,
        }
    )
    return ObjectsTable(frame, centroids, emb, embedder.name)


def scene_objects(scene: Scene, *, embedder, seed: int,
                  background: tuple[str, ...] | list[str] = ()) -> ObjectsTable:
    """A synthetic scene's GT objects as the tagger would report them, embedded (see
    ``questmaps.label.data.rooms_from_scene``); room ids are left for the assignment step.

    background: captions (case and spaces aside) that are dropped, as the 3D object map drops the
    masks captioned so (``detections.background``: the tagger's spurious "wall" and "floor" are
    no objects)."""
    from questmaps.label.data import rooms_from_scene

    rooms = rooms_from_scene(scene, embedder=embedder, seed=seed)
    captions = [c for r in rooms for c in r.captions]
    cents = (
        np.concatenate([r.centroids for r in rooms]).astype(np.float32)
        if rooms
        else np.zeros((0, 3), np.float32)
    ).reshape(-1, 3)
    emb = (
        np.concatenate([r.embeddings for r in rooms]).astype(np.float32)
        if captions
        else np.zeros((0, embedder.dim), np.float32)
    )
    bg = {w.strip().lower() for w in background}
    if bg and captions:
        keep = np.array([c.strip().lower() not in bg for c in captions], bool)
        captions = [c for c, k in zip(captions, keep) if k]
        cents, emb = cents[keep], emb[keep]
    n = len(captions)
    frame = pd.DataFrame(
        {
            "object_id": np.arange(n, dtype=np.int32),
            "room_id": np.full(n, -1, np.int32),
            "level": np.zeros(n, np.int16),
            "caption": captions,
        }
    )
    return ObjectsTable(frame, cents, emb, embedder.name)


def frames_objects(folder: Path, *, config, embedder, progress: bool = True,
                   points: np.ndarray | None = None) -> tuple[ObjectsTable, str]:
    """The 3D object map fused from a scene folder's posed RGB-D ``frames/``
    (``questmaps.objects.export.object_map_for_folder`` with the config's ``object_map`` and
    ``detections`` sections), as an objects table in ``embedder``'s space, and a note saying what
    was read and skipped. points: the scene's scan (already read), which the frames are
    registered against (``object_map.register_to_scan``)."""
    from questmaps.objects.export import object_map_for_folder

    res = object_map_for_folder(folder, config=config.object_map, detect=config.detections, embedder=embedder,
                                progress=progress, reference_points=points)
    r = res.records
    n = len(r)
    frame = pd.DataFrame(
        {
            "object_id": np.arange(n, dtype=np.int32),
            "room_id": np.full(n, -1, np.int32),
            "level": np.asarray(r.levels, np.int16).reshape(n),
            "caption": list(r.captions),
            "detections": np.asarray(r.detections, np.int32).reshape(n),
        }
    )
    emb = np.asarray(r.embeddings, np.float32).reshape(n, -1) if n else np.zeros((0, embedder.dim), np.float32)
    table = ObjectsTable(frame, np.asarray(r.centroids, np.float32).reshape(n, 3), emb, res.embedder or embedder.name)
    skipped = sum(res.frames.skipped.values())
    note = (f"objects: {n} fused from {res.frames.read} posed RGB-D frames"
            + (f" ({skipped} skipped: {', '.join(f'{k} {v}' for k, v in res.frames.skipped.items())})" if skipped else ""))
    return table, note
