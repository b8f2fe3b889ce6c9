"""One scene -> one map bundle: levels, raster, segmentation, objects, assign, label, bundle.

``map_scene`` is what ``questmaps map`` runs: it reads the input (a point-cloud file or a scene
folder), builds the models, shows a progress bar per stage, writes the bundle and returns a
``MapSummary`` with per-stage timings. ``build_map`` is the in-memory core over ready rasters,
a segmenter, a labeler and an objects table (what tests and notebooks call directly).

Objects come from an objects table (``--objects``), or, for a synthetic scene folder, from its GT
objects passed through the synthetic tagger (``questmaps.label.tagger``); a bare point cloud has
none, so its rooms stay unlabeled. Objects from posed RGB-D frames will plug in at that step.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, Self

import numpy as np

from questmaps.assign import NO_ROOM, assign_objects
from questmaps.bundle import MapBundle, MapRoom, MapTransition, empty_objects, write_bundle
from questmaps.errors import InputError
from questmaps.map_inputs import load_objects, load_scene, scene_objects, segment_rooms
from questmaps.objects.table import ObjectsTable
from questmaps.raster import Raster
from questmaps.scene import Level, Scene
from questmaps.segment.types import Segmentation

# The shipped checkpoints live in the repository's models/ folder, wherever the command runs from.
MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
DEFAULT_SEGMENTER_CHECKPOINT = MODELS_DIR / "segmenter-compact-multi.pt"
DEFAULT_LABELER_CHECKPOINT = MODELS_DIR / "labeler-compact-contrastive.pt"


class Segmenter(Protocol):
    def segment(self, raster: Raster) -> Segmentation: ...


class Labeler(Protocol):
    """What ``build_map`` needs of a room labeler (``questmaps.label``)."""

    embedder_name: str
    dim: int

    def label_rooms(
        self, rooms: list[np.ndarray]
    ):  # -> LabelResult(labels, scores, embeddings, ...)
        ...


@dataclass
class MapSummary:
    """What ``map_scene`` did.

    labeled_rooms: rooms with a room type; queryable_rooms: rooms with an embedding (>= 1 object);
    labels: room type -> count; timings_s: wall-clock seconds per stage, in run order.
    """

    bundle: Path
    scene_id: str
    levels: int
    rooms: int
    transitions: int
    objects: int
    labeled_rooms: int
    queryable_rooms: int
    labels: dict[str, int]
    segmenter: str
    labeler: str
    timings_s: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def total_s(self) -> float:
        return float(sum(self.timings_s.values()))


class _Stages:
    """A rich progress bar per stage plus wall-clock timings (``timings_s``)."""

    def __init__(self, *, show: bool) -> None:
        self.timings_s: dict[str, float] = {}
        self._progress = None
        if show:
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self._progress = Progress(
                TextColumn("{task.description:<10}"),
                BarColumn(),
                TextColumn("{task.completed}/{task.total}"),
                TimeElapsedColumn(),
            )

    def __enter__(self) -> Self:
        if self._progress is not None:
            self._progress.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.stop()

    @contextmanager
    def stage(self, name: str, total: int = 1) -> Iterator[callable]:
        """Time a stage; yields ``advance()`` to move its bar by one item (``total`` items)."""
        task = self._progress.add_task(name, total=max(total, 1)) if self._progress else None
        t0 = time.perf_counter()

        def advance(n: int = 1) -> None:
            if task is not None:
                self._progress.advance(task, n)

        yield advance
        self.timings_s[name] = self.timings_s.get(name, 0.0) + time.perf_counter() - t0
        if task is not None:
            self._progress.update(task, completed=max(total, 1))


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
    voxel_m: float = 0.05,
    stages: _Stages | None = None,
) -> MapBundle:
    """Segment ``rasters``, put ``objects`` into rooms, label the rooms; returns the map in memory.

    scene: its points (float32 (N, 3) m) feed the bundle's downsampled cloud; its levels name the
    storeys. objects: ``frame.room_id`` is ignored and recomputed; None or empty -> no labels.
    voxel_m: voxel size (m) of the stored cloud.
    """
    stages = stages or _Stages(show=False)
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
        pts, cols, prooms = _downsample(scene, segs, levels, voxel_m=voxel_m)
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


def _downsample(
    scene: Scene, segs: Sequence[Segmentation], levels: Sequence[Level], *, voxel_m: float
):
    """Voxel-downsampled points float32 (M, 3) m, colours uint8 (M, 3) or None, each point's room
    int32 (M,) (the room mask of its level's cell; -1 outside rooms)."""
    pts = scene.points
    if len(pts) == 0:
        return pts, None, np.zeros(0, np.int32)
    # One point per occupied voxel (the first in scan order): exact integer voxel keys and one
    # np.unique, a third of the CPU time of open3d's voxel_down_sample with its float64 copies.
    voxel = np.floor((pts - pts.min(0)) / voxel_m).astype(np.int64)
    span = voxel.max(0) + 1
    _, keep = np.unique(
        voxel[:, 0] + span[0] * (voxel[:, 1] + span[1] * voxel[:, 2]), return_index=True
    )
    out = pts[keep]
    cols = scene.colors[keep] if scene.colors is not None else None
    rooms = np.full(len(out), NO_ROOM, np.int32)
    by_level = {s.level: s for s in segs}
    if not by_level or not levels:
        return out, cols, rooms
    from questmaps.levels import split_levels

    for lv, idx in zip(levels, split_levels(out, list(levels))):  # the storeys' own cut
        seg = by_level.get(lv.index)
        if seg is None:
            continue
        owner = np.full(seg.grid.shape, NO_ROOM, np.int32)
        for r in seg.rooms:
            owner[r.mask] = r.room_id
        cr = np.floor(seg.grid.world_to_pixel(out[idx, :2])).astype(np.int64)
        ok = (
            (cr[:, 0] >= 0)
            & (cr[:, 0] < seg.grid.width)
            & (cr[:, 1] >= 0)
            & (cr[:, 1] < seg.grid.height)
        )
        rooms[idx[ok]] = owner[cr[ok, 1], cr[ok, 0]]
    return out, cols, rooms


def map_scene(
    input_path: str | Path,
    *,
    out: str | Path,
    segmenter: str = "maskrcnn",
    checkpoint: str | Path | None = None,
    labeler_checkpoint: str | Path | None = None,
    objects: str | Path | None = None,
    raster_params: dict | None = None,
    segmenter_params: dict | None = None,
    tagger_seed: int = 0,
    voxel_m: float = 0.05,
    pictures: bool = True,
    progress: bool = True,
    units: str = "auto",
) -> MapSummary:
    """Map one scene and write its bundle to ``out``.

    input_path: a point-cloud file (see ``questmaps.io.pointcloud.read_points``) or a scene folder.
    segmenter: ``"maskrcnn"`` (``checkpoint``, default ``models/segmenter-compact-multi.pt``),
        ``"hybrid"`` (the same with geometric fill-in, ``questmaps.segment.hybrid``),
        ``"geometric"`` (no model) or ``"gt"`` (the scene folder's GT rooms; for evaluation).
    labeler_checkpoint: default ``models/labeler-compact-contrastive.pt``; when that default file
        is missing, the training-free averaged-embedding labeler is used and the summary says so.
    objects: an objects table (Parquet: centroid + caption, embeddings optional; see
        ``questmaps.objects.table``). Without it a synthetic scene folder's GT objects go through
        the tagger (seeded by ``tagger_seed``); a bare point cloud gets no objects.
    raster_params: keyword arguments of ``questmaps.rasterize_scenes.rasterize_scene`` (cell, ...).
    segmenter_params: the params.yaml ``segmenter`` section (score threshold, geometric and hybrid
        settings); the built-in defaults when None.
    units: of a point-cloud file: ``auto`` (millimetre files are refused with a message), ``m``
        or ``mm`` (divided by 1000).
    Raises InputError / CheckpointError with a one-line message naming the file.
    """
    from questmaps.map_inputs import build_labeler, build_segmenter_for, rasterize_levels

    input_path, out = Path(input_path), Path(out)
    with _Stages(show=progress) as stages:
        with stages.stage("load", 1):
            scene = load_scene(input_path, units=units)
        with stages.stage("levels", 1):
            scene = _with_levels(scene)
        with stages.stage("raster", max(len(scene.levels), 1)) as advance:
            rasters = rasterize_levels(scene, raster_params or {})
            advance(len(rasters))
        has_objects = objects is not None or bool(scene.objects)
        with stages.stage("models", 1):
            seg_model, seg_name = build_segmenter_for(
                segmenter,
                checkpoint=checkpoint,
                scene=scene,
                default_checkpoint=DEFAULT_SEGMENTER_CHECKPOINT,
                params=segmenter_params,
            )
            labeler, embedder, labeler_name, label_notes = None, None, "none (no objects)", []
            if has_objects or labeler_checkpoint is not None:  # no objects: nothing to label with
                labeler, embedder, labeler_name, label_notes = build_labeler(
                    labeler_checkpoint, default_checkpoint=DEFAULT_LABELER_CHECKPOINT
                )
        with stages.stage("objects", 1):
            table = None
            if objects is not None:
                table = load_objects(Path(objects), labeler=labeler, embedder=embedder)
            elif scene.objects:
                table = scene_objects(scene, embedder=embedder, seed=tagger_seed)
        bundle = build_map(
            scene,
            rasters=rasters,
            segmenter=seg_model,
            labeler=labeler,
            objects=table,
            voxel_m=voxel_m,
            stages=stages,
        )
        bundle.meta.update(
            {
                "segmenter": bundle.meta.get("segmenter") or seg_name,
                "segmenter_model": seg_name,
                "labeler": labeler_name if len(bundle.objects) else "none (no objects)",
                "source": input_path.name,
                "objects_source": (
                    Path(objects).name
                    if objects is not None
                    else "scene GT objects through the synthetic tagger"
                    if scene.objects
                    else "none"
                ),
                "params": {
                    "raster": raster_params or {},
                    "voxel_m": voxel_m,
                    "tagger_seed": tagger_seed,
                },
                **(
                    {"levelling_rotation": scene.meta["levelling_rotation"]}
                    if "levelling_rotation" in scene.meta
                    else {}
                ),
            }
        )
        bundle.meta["notes"] = list(dict.fromkeys(label_notes + bundle.meta.get("notes", [])))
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

    A bare scan is first rotated so its floor is level (``questmaps.levels.correct_tilt``); the
    whole map is then in that levelled frame and ``meta["levelling_rotation"]`` records the
    rotation (3x3, row-major; levelled = R @ original), absent when none was needed.
    """
    if scene.levels:
        return scene
    from questmaps.levels import correct_tilt, estimate_levels

    points, rotation = correct_tilt(scene.points)
    if not np.allclose(rotation, np.eye(3)):
        scene.points = np.asarray(points, np.float32)
        scene.meta["levelling_rotation"] = np.round(rotation, 6).tolist()
    scene.levels = list(estimate_levels(scene.points))
    if not scene.levels:
        raise InputError("no floor found in the point cloud", scene.meta.get("source"))
    return scene


def _figures(bundle: MapBundle, folder: Path) -> None:
    from questmaps.viz.overview import plot_overview
    from questmaps.viz.ply import write_room_ply

    plot_overview(bundle, folder / "overview.png")
    if bundle.points is not None and len(bundle.points):
        write_room_ply(bundle, folder / "rooms.ply")


def summary_table(summary: MapSummary):
    """A rich Table of ``summary`` (rooms, doorways, labels, time per stage)."""
    from rich.table import Table

    t = Table(title=f"map of {summary.scene_id} -> {summary.bundle}", show_header=False)
    t.add_column("what", style="bold")
    t.add_column("value")
    t.add_row("levels", str(summary.levels))
    t.add_row(
        "rooms",
        f"{summary.rooms} ({summary.labeled_rooms} labeled, {summary.queryable_rooms} queryable)",
    )
    t.add_row("doorways", str(summary.transitions))
    t.add_row("objects", str(summary.objects))
    t.add_row("labels", ", ".join(f"{k} x{v}" for k, v in sorted(summary.labels.items())) or "none")
    t.add_row("segmenter", summary.segmenter)
    t.add_row("labeler", summary.labeler)
    t.add_row(
        "time",
        "  ".join(f"{k} {v:.2f}s" for k, v in summary.timings_s.items())
        + f"  | total {summary.total_s:.2f}s",
    )
    for n in summary.notes:
        t.add_row("note", n)
    return t
