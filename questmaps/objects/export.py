"""Posed RGB-D frames -> the objects table: read, detect, fuse (one call, with a progress bar).

``build_object_map`` is what ``questmaps objects SCENE_OR_FRAMES --out objects.parquet`` runs: it
reads ``frames/`` (``questmaps.io.frames``), median-filters their depth (``depth_median_px``), refines their poses (``questmaps.objects.odometry``,
when ``refine_poses`` is on), detects each frame
(``questmaps.objects.detect.detect_frame``: masks + features), fuses the detections
(``questmaps.objects.fusion.fuse``) and returns the objects as ``ObjectRecords``; with ``out`` it
also writes the objects table and ``object_points.npz`` beside it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from questmaps.config import ObjectMapConfig
from questmaps.io.frames import FrameStats, iter_frames, read_frames_index, resolve_frames_folder
from questmaps.objects.detect import DetectStats, detect_frame
from questmaps.objects.fusion import ObjectMap, fuse
from questmaps.objects.lift import median_depth
from questmaps.objects.odometry import OdometryStats, refine_poses
from questmaps.objects.records import ObjectRecords, make_records, write_object_records
from questmaps.objects.support import back_thin_boxes
from questmaps.scene import Level


@dataclass(frozen=True)
class ObjectMapResult:
    """What ``build_object_map`` made.

    records: the objects (table order = ``object_map.objects`` order).
    object_map: the fused map (points, features, caption votes, per-object sources).
    embedder: the features' embedding space (the table's ``embedder`` metadata).
    frames: what the frame reader read and skipped. detect: what the mask filters dropped.
    odometry: what the pose refinement registered (all zero when it is off).
    """

    records: ObjectRecords
    object_map: ObjectMap
    embedder: str
    frames: FrameStats
    detect: DetectStats
    odometry: OdometryStats = dataclasses.field(default_factory=OdometryStats)


def records_from_map(omap: ObjectMap, *, levels: Sequence[Level] = (), dim: int | None = None) -> ObjectRecords:
    """The fused objects as table records (rooms unassigned; storeys from ``levels`` if given).

    dim: the embedding width of an empty map (default: the map's, else 1).
    """
    objs = omap.objects
    width = omap.dim or dim or 1
    centroids = np.array([o.centroid for o in objs]).reshape(-1, 3)
    level_ids = None
    if levels:
        from questmaps.objects.assign import object_levels

        level_ids = object_levels(centroids, levels)
    return make_records(
        captions=[o.caption for o in objs],
        embeddings=np.array([o.feature for o in objs], np.float32).reshape(len(objs), width),
        boxes=[o.box for o in objs], centroids=centroids, detections=[o.detections for o in objs],
        source_ids=[o.source_id for o in objs], levels=level_ids, points=[o.points for o in objs],
        dim=width,
    )


def build_object_map(
    frames_folder: str | Path,
    *,
    mask_generator,
    feature_extractor,
    config: ObjectMapConfig | None = None,
    detect_kwargs: dict | None = None,
    levels: Sequence[Level] = (),
    out: str | Path | None = None,
    progress: bool = True,
    reference_points: np.ndarray | None = None,
) -> ObjectMapResult:
    """The object map of a frames folder (or a scene folder with ``frames/``).

    mask_generator, feature_extractor: ``questmaps.objects.masks`` / ``features`` instances (see
    ``questmaps.objects.detect_config.build_detectors``). config: fusion parameters (default
    ``ObjectMapConfig()``). detect_kwargs: ``detect_frame`` filter arguments (``min_mask_px``,
    ``max_box_frac``, ``min_confidence``, ``background``: ``DetectConfig.filter_kwargs()``). levels: storeys for the objects' ``level`` column,
    and the floors a rug merged with the furniture on it is cut back to (``fuse``'s ``floors``).
    out: when given, the objects table is written there and ``object_points.npz`` beside it.
    reference_points: float (N, 3) the building's registered scan in the frames' world frame;
        with ``config.register_to_scan`` the pose refinement registers every frame against it.
    Bad frames are skipped and counted (``frames``, ``object_map.stats``), never fatal.
    """
    config = config or ObjectMapConfig()
    reference = reference_points if config.register_to_scan else None
    folder = resolve_frames_folder(frames_folder)
    index = read_frames_index(folder)
    fstats, dstats, ostats = FrameStats(), DetectStats(), OdometryStats()

    def detections() -> Iterator:
        frames = iter_frames(folder, index=index, stats=fstats)
        if config.depth_median_px > 1:
            frames = (dataclasses.replace(f, depth_m=median_depth(f.depth_m, config.depth_median_px))
                      for f in frames)
        if config.refine_poses:
            frames = refine_poses(frames, stats=ostats, reference=reference, **config.odometry_kwargs())
        for frame in frames:
            yield frame, detect_frame(frame, mask_generator, feature_extractor, stats=dstats,
                                      **(detect_kwargs or {}))

    with _progress(len(index.frames), enabled=progress) as advance:
        omap = fuse(detections(), on_frame=advance, floors=[lv.floor_z for lv in levels], **config.fuse_kwargs())
    records = records_from_map(omap, levels=levels, dim=getattr(feature_extractor, "dim", None))
    if reference is not None and config.thin_backing_m > 0 and len(records):
        boxes, _ = back_thin_boxes(records.boxes, reference, max_thickness_m=config.thin_backing_m)
        records = dataclasses.replace(records, boxes=boxes)
    embedder = str(getattr(feature_extractor, "name", ""))
    if out is not None:
        write_object_records(records, out, embedder=embedder)
    return ObjectMapResult(records=records, object_map=omap, embedder=embedder, frames=fstats, detect=dstats,
                           odometry=ostats)


class _progress:
    """A rich bar over the frames (``advance(n_done)``), or nothing when disabled."""

    def __init__(self, total: int, *, enabled: bool) -> None:
        self.total, self.enabled, self._bar = total, enabled, None

    def __enter__(self):
        if not self.enabled:
            return lambda n: None
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        self._bar = Progress(TextColumn("object map"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                             transient=True)
        self._bar.start()
        task = self._bar.add_task("frames", total=self.total)
        return lambda n: self._bar.update(task, completed=n)

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.stop()


def object_map_for_folder(
    folder: str | Path,
    *,
    config: ObjectMapConfig | None = None,
    detect=None,
    embedder=None,
    out: str | Path | None = None,
    progress: bool = True,
    reference_points: np.ndarray | None = None,
    runtime: str = "auto",
) -> ObjectMapResult:
    """``build_object_map`` of a scene folder with ``frames/`` or a bare frames folder, detectors
    built from ``detect`` (a ``DetectConfig``; default: its defaults).

    For a scene folder its levels fill the ``level`` column and its objects' categories caption
    the ``render`` / ``caption`` detections of generated frames (instance id = object_id + 1);
    embedder: the caption extractor's text embedder (default: the bundled sentence encoder, run
    where ``runtime`` says: ``auto`` | ``onnx`` | ``torch``).
    reference_points: the scan to register the frames against (``build_object_map``); for a
    scene folder, when not given and the config registers to the scan, the folder's own points.
    """
    from questmaps.errors import InputError
    from questmaps.io.scene_folder import is_scene_folder, read_scene
    from questmaps.objects.detect_config import DetectConfig, build_detectors
    from questmaps.objects.features import categories_of_objects

    detect = detect or DetectConfig()
    levels, categories = (), {}
    config = config or ObjectMapConfig()
    if is_scene_folder(folder):
        wants_scan = reference_points is None and config.refine_poses and config.register_to_scan
        try:
            scene = read_scene(folder, load_points=wants_scan)
        except InputError:  # a scene description without its cloud: no scan to register to
            scene, wants_scan = read_scene(folder, load_points=False), False
        levels, categories = scene.levels, categories_of_objects(scene.objects)
        if wants_scan and scene.points is not None and len(scene.points):
            reference_points = scene.points
    masks, feats = build_detectors(detect, categories=categories, embedder=embedder, runtime=runtime)
    return build_object_map(
        folder, mask_generator=masks, feature_extractor=feats, config=config, levels=levels, out=out,
        reference_points=reference_points,
        detect_kwargs=detect.filter_kwargs(),
        progress=progress,
    )
