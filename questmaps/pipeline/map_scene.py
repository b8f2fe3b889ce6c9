"""One scene -> one map bundle: levels, raster, segmentation, objects, assign, label, bundle.

``map_scene`` is what ``questmaps map`` runs: it reads the input (a point-cloud file or a scene
folder), builds the models from the config (``questmaps.config``; ``map_scene(path, out=...)``
with no config builds exactly what the command builds with the repository's params.yaml), shows
a progress bar per stage, writes the bundle and returns a ``MapSummary`` with per-stage timings.
``build_map`` is the in-memory core over ready rasters, a segmenter, a labeler and an objects
table (what tests and notebooks call directly).

Objects come from an objects table (``--objects``); else, for a scene folder with posed RGB-D
``frames/``, from the 3D object map fused from them (``questmaps.objects``: masks, features,
ConceptGraphs-style fusion, as the config's ``detections`` and ``object_map`` sections say);
else, for a synthetic scene folder, from its GT objects passed through the synthetic tagger
(``questmaps.label.tagger``); a bare point cloud has none, so its rooms stay unlabeled.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Protocol

import numpy as np

from questmaps.config import Config, MapConfig, load_config
from questmaps.errors import InputError
from questmaps.io.frames import has_frames
from questmaps.objects.assign import NO_ROOM, assign_objects
from questmaps.objects.table import ObjectsTable
from questmaps.pipeline.cloud import downsample_cloud
from questmaps.pipeline.inputs import (
    frames_objects,
    load_objects,
    load_scene,
    scene_objects,
    segment_rooms,
)
from questmaps.pipeline.progress import Stages
from questmaps.pipeline.summary import MapSummary
from questmaps.raster.grid import Raster
from questmaps.scene import Level, Scene
from questmaps.segment.types import Segmentation, Segmenter
from questmaps.topomap.bundle import write_bundle
from questmaps.topomap.records import MapBundle, MapRoom, MapTransition, empty_objects


class Labeler(Protocol):
    """What ``build_map`` needs of a room labeler (``questmaps.label``)."""

    embedder_name: str
    dim: int

    def label_rooms(
        self, rooms: list[np.ndarray]
    ):  # -> LabelResult(labels, scores, embeddings, ...)
        ...


def renumber(segmentations: Sequence[Segmentation]) -> list[Segmentation]:
    """Copies whose room and transition ids are unique across levels.

    Ids already unique over all levels are kept (the GT segmenter's, whose stair transitions
    join rooms of two levels); otherwise rooms and transitions are numbered 0.., level by level,
    and each transition's room_a / room_b follow their rooms.
    """
    from dataclasses import replace

    room_ids = [r.room_id for s in segmentations for r in s.rooms]
    door_ids = [t.transition_id for s in segmentations for t in s.transitions]
    if len(set(room_ids)) == len(room_ids) and len(set(door_ids)) == len(door_ids):
        return list(segmentations)
    out, next_room, next_door = [], 0, 0
    for seg in segmentations:
        ids = {}
        rooms = []
        for r in seg.rooms:
            ids[r.room_id] = next_room
            rooms.append(replace(r, room_id=next_room))
            next_room += 1
        doors = []
        for t in seg.transitions:
            doors.append(
                replace(
                    t, transition_id=next_door, room_a=ids.get(t.room_a), room_b=ids.get(t.room_b)
                )
            )
            next_door += 1
        out.append(replace(seg, rooms=rooms, transitions=doors))
    return out


def label_rooms(
    room_ids: Sequence[int],
    areas_m2: Sequence[float],
    objects: ObjectsTable,
    labeler: Labeler | None,
) -> dict[int, tuple[str, float, np.ndarray | None]]:
    """room_id -> (label, score, embedding float32 (D,) or None) for the rooms ``room_ids``.

    The labeler sees each room's object embeddings, float32 (k_i, D), and its floor area (m^2),
    which labels a room without objects from the area prior. Such a room gets no embedding: a zero
    row would tie with every query at cosine 0, so it is left out of the ranking instead.
    Without objects anywhere nothing is labeled (labels need objects) and the result is empty.
    """
    if labeler is None or len(objects) == 0 or not room_ids:
        return {}
    rid = objects.frame["room_id"].to_numpy()
    groups = [objects.embeddings[rid == r] for r in room_ids]
    result = labeler.label_rooms(groups, areas_m2=list(areas_m2))
    emb = np.asarray(result.embeddings, np.float32)
    return {
        r: (str(result.labels[i]), float(result.scores[i]), emb[i] if len(groups[i]) else None)
        for i, r in enumerate(room_ids)
    }


def build_map(
    scene: Scene,
    *,
    rasters: Sequence[Raster],
    segmenter: Segmenter,
    labeler: Labeler | None,
    objects: ObjectsTable | None,
    voxel_m: float | None = None,
    stages: Stages | None = None,
) -> MapBundle:
    """Segment ``rasters``, put ``objects`` into rooms, label the rooms; returns the map in memory.

    scene: its points (float32 (N, 3) m) feed the bundle's downsampled cloud; its levels name the
    storeys. objects: ``frame.room_id`` is ignored and recomputed; None or empty -> no labels.
    voxel_m: voxel size (m) of the stored cloud (default: ``MapConfig().voxel_m``).
    """
    stages = stages or Stages(show=False)
    voxel_m = MapConfig().voxel_m if voxel_m is None else voxel_m
    with stages.stage("segment", len(rasters)) as advance:
        segs = []
        for r in rasters:
            segs.append(segment_rooms(segmenter, r))
            advance()
        segs = renumber(segs)
    levels = list(scene.levels) or [Level(r.level, r.floor_z, r.ceiling_z) for r in rasters]
    objects = objects if objects is not None else empty_objects()
    with stages.stage("assign", 1):
        asg = assign_objects(objects.centroids, segmentations=segs, levels=levels)
        frame = objects.frame.copy()
        frame["room_id"] = asg.room_id
        frame["level"] = asg.level
        objects = ObjectsTable(frame, objects.centroids, objects.embeddings, objects.embedder)
    room_ids = [r.room_id for s in segs for r in s.rooms]
    areas = [float(r.polygon.area) for s in segs for r in s.rooms]
    with stages.stage("label", 1):
        labels = label_rooms(room_ids, areas, objects, labeler)
    counts = Counter(int(r) for r in objects.frame["room_id"] if r != NO_ROOM)
    rooms = []
    for s in segs:
        for r in s.rooms:
            lab, score, emb = labels.get(r.room_id, ("unlabeled", float("nan"), None))
            rooms.append(
                MapRoom(
                    r.room_id,
                    s.level,
                    r.polygon,
                    lab,
                    score,
                    emb,
                    float(r.score),
                    counts[r.room_id],
                )
            )
    transitions = [
        MapTransition(t.transition_id, s.level, t.polygon, t.room_a, t.room_b, float(t.score))
        for s in segs
        for t in s.transitions
    ]
    with stages.stage("cloud", 1):
        pts, cols, prooms = downsample_cloud(scene, segs, levels, voxel_m=voxel_m)
    notes = [n for s in segs for n in s.notes]
    if len(objects) == 0:
        notes.append(
            "no objects: rooms and doorways only; labels and queries need objects (--objects FILE)"
        )
    embedder = (
        objects.embedder
        if len(objects)
        else (getattr(labeler, "embedder_name", "") if labeler else "")
    )
    dim = objects.dim if len(objects) else (int(getattr(labeler, "dim", 0)) if labeler else 0)
    if labels:
        embedder, dim = labeler.embedder_name, int(labeler.dim)
    return MapBundle(
        scene_id=scene.scene_id,
        levels=levels,
        rooms=rooms,
        transitions=transitions,
        objects=objects,
        rasters=list(rasters),
        embedder=embedder,
        embedding_dim=dim,
        points=pts,
        point_rooms=prooms,
        point_colors=cols,
        meta={"segmenter": segs[0].method if segs else "", "notes": list(dict.fromkeys(notes))},
    )


def map_scene(
    input_path: str | Path,
    *,
    out: str | Path,
    config: Config | None = None,
    segmenter: str | Segmenter | None = None,
    checkpoint: str | Path | None = None,
    labeler_checkpoint: str | Path | None = None,
    objects: str | Path | None = None,
    pictures: bool = True,
    progress: bool = True,
    units: str = "auto",
) -> MapSummary:
    """Map one scene and write its bundle to ``out``.

    input_path: a point-cloud file (see ``questmaps.io.pointcloud.read_points``) or a scene folder.
    config: the typed params (``questmaps.config.load_config()`` when None: the repository's
        params.yaml, or the built-in defaults of an installed package) — raster, segmenter,
        labeler and map sections.
    segmenter: a name overriding ``config.map.segmenter`` (``maskrcnn`` | ``hybrid`` |
        ``geometric`` | ``gt``), or a ready segmenter object.
    checkpoint, labeler_checkpoint: override the config's default checkpoints (see
        ``questmaps.segment.build_segmenter``, ``questmaps.label.build_room_labeler``).
    objects: an objects table (Parquet: centroid + caption, embeddings optional; see
        ``questmaps.objects.table``). Without it a synthetic scene folder's GT objects go through
        the tagger (seeded by ``config.map.tagger_seed``); a bare point cloud gets no objects.
    units: of a point-cloud file: ``auto`` (millimetre files are refused with a message), ``m``
        or ``mm`` (divided by 1000).
    Raises InputError / CheckpointError with a one-line message naming the file.
    """
    from questmaps.label.build import build_room_labeler
    from questmaps.raster.scenes import rasterize_scene
    from questmaps.segment.build import build_segmenter, describe

    config = config if config is not None else load_config()
    input_path, out = Path(input_path), Path(out)
    with Stages(show=progress) as stages:
        with stages.stage("load", 1):
            scene = load_scene(input_path, units=units)
        with stages.stage("levels", 1):
            scene = _with_levels(scene)
        with stages.stage("raster", max(len(scene.levels), 1)) as advance:
            rasters = rasterize_scene(scene, **asdict(config.raster))
            advance(len(rasters))
        from_frames = objects is None and input_path.is_dir() and has_frames(input_path)
        has_objects = objects is not None or from_frames or bool(scene.objects)
        _prefetch_late_imports(pictures)
        with stages.stage("models", 1):
            if segmenter is not None and not isinstance(segmenter, str):
                seg_model = segmenter
            else:
                seg_model = build_segmenter(config, name=segmenter, checkpoint=checkpoint, scene=scene)
            seg_name = describe(seg_model)
            labeler, embedder, labeler_name, label_notes = None, None, "none (no objects)", []
            if has_objects or labeler_checkpoint is not None:  # no objects: nothing to label with
                built = build_room_labeler(config, checkpoint=labeler_checkpoint)
                labeler, embedder = built.labeler, built.embedder
                labeler_name, label_notes = built.description, built.notes
        objects_source, object_notes = "none", []
        with stages.stage("objects", 1):
            table = None
            if objects is not None:
                table = load_objects(Path(objects), labeler=labeler, embedder=embedder)
                objects_source = Path(objects).name
            elif from_frames:
                table, note = frames_objects(input_path, config=config, embedder=embedder, progress=progress,
                                             points=scene.points)
                objects_source, object_notes = "3D object map from the posed RGB-D frames", [note]
            elif scene.objects:
                table = scene_objects(scene, embedder=embedder, seed=config.map.tagger_seed,
                                      background=config.detections.background)
                objects_source = "scene GT objects through the synthetic tagger"
        bundle = build_map(
            scene,
            rasters=rasters,
            segmenter=seg_model,
            labeler=labeler,
            objects=table,
            voxel_m=config.map.voxel_m,
            stages=stages,
        )
        bundle.meta.update(
            {
                "segmenter": bundle.meta.get("segmenter") or seg_name,
                "segmenter_model": seg_name,
                "labeler": labeler_name if len(bundle.objects) else "none (no objects)",
                "source": input_path.name,
                "objects_source": objects_source,
                "params": {
                    "raster": asdict(config.raster),
                    "voxel_m": config.map.voxel_m,
                    "tagger_seed": config.map.tagger_seed,
                },
                **(
                    {"levelling_rotation": scene.meta["levelling_rotation"]}
                    if "levelling_rotation" in scene.meta
                    else {}
                ),
            }
        )
        bundle.meta["notes"] = list(dict.fromkeys(label_notes + object_notes + bundle.meta.get("notes", [])))
        with stages.stage("write", 1):
            bundle.meta["timings_s"] = {k: round(v, 3) for k, v in stages.timings_s.items()}
            write_bundle(bundle, out, figures=_figures if pictures else None)
    labeled = [r.label for r in bundle.rooms if r.label not in ("unlabeled", "unknown")]
    return MapSummary(
        bundle=out,
        scene_id=bundle.scene_id,
        levels=len(bundle.levels),
        rooms=len(bundle.rooms),
        transitions=len(bundle.transitions),
        objects=len(bundle.objects),
        labeled_rooms=len(labeled),
        queryable_rooms=sum(r.embedding is not None for r in bundle.rooms),
        labels=dict(Counter(labeled)),
        segmenter=bundle.meta["segmenter_model"],
        labeler=bundle.meta["labeler"],
        timings_s=dict(stages.timings_s),
        notes=bundle.meta["notes"],
    )


def _with_levels(scene: Scene) -> Scene:
    """``scene`` with storeys: a scene folder's own, or (a bare scan) levelled and estimated.

    A bare scan is first rotated so its floor is level (``questmaps.levels.level_scan``); the
    whole map is then in that levelled frame and ``meta["levelling_rotation"]`` records the
    rotation (3x3, row-major; levelled = R @ original), absent when none was needed.
    """
    if scene.levels:
        return scene
    from questmaps.levels import level_scan

    points, rotation, levels = level_scan(scene.points)
    if not np.allclose(rotation, np.eye(3)):
        scene.points = np.asarray(points, np.float32)
        scene.meta["levelling_rotation"] = np.round(rotation, 6).tolist()
    scene.levels = list(levels)
    if not scene.levels:
        raise InputError("no floor found in the point cloud", scene.meta.get("source"))
    return scene


def _prefetch_late_imports(pictures: bool) -> None:
    """Import, on a background thread while the map is computed, what only its last stages need:
    matplotlib's pyplot (the overview picture, drawn last) and scipy's KD-tree (objects outside
    every room, ``assign_objects``).

    Each is a few tenths of a second of pure-Python import work; segmentation and labeling spend
    most of their time in ONNX Runtime, OpenCV and numpy, which release the GIL, so the imports
    mostly run on the second core. A stage that needs a module before the thread has it waits for
    it under Python's import lock, so nothing is imported twice or half.
    """
    import sys
    import threading

    names = (["matplotlib.pyplot"] if pictures else []) + ["scipy.spatial"]
    names = [n for n in names if n not in sys.modules]
    if not names:
        return

    def load() -> None:
        import importlib

        for name in names:
            try:
                if name == "matplotlib.pyplot":
                    import matplotlib

                    matplotlib.use("Agg")
                importlib.import_module(name)
            except Exception:  # noqa: BLE001 - the stage's own import reports any problem
                pass

    threading.Thread(target=load, name="questmaps-prefetch", daemon=True).start()


def _figures(bundle: MapBundle, folder: Path) -> None:
    from questmaps.viz.overview import plot_overview
    from questmaps.viz.ply import write_room_ply

    plot_overview(bundle, folder / "overview.png")
    if bundle.points is not None and len(bundle.points):
        write_room_ply(bundle, folder / "rooms.ply")
