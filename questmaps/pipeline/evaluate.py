"""The complete pipeline scored end to end (the paper's Table III).

For every scene of a split: its levels are segmented (each segmenter asked for), the objects
(ground-truth objects through the synthetic tagger, or a fused 3D object map) are put into the
predicted rooms as ``questmaps map`` does (``questmaps.objects.assign``), every labeler labels
those rooms, and ``questmaps.metrics.end_to_end.labelled_map50`` scores the labelled rooms
against the ground-truth rooms: a room counts when IoU >= 0.5 **and** its label is right. The
``gt`` segmenter (ground-truth rooms) gives the row that isolates labeling from segmentation.

Rooms are those the map keeps (the segmenter's operating threshold), since they, not every
low-score candidate, receive the objects. Each segmentation is computed once per scene and shared
by every labeler and object source.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from rich.progress import track

from questmaps.config import Config
from questmaps.errors import InputError
from questmaps.io.scene_folder import read_scene
from questmaps.label.data import RoomObjects
from questmaps.metrics.end_to_end import LabelledLevel, labelled_map50
from questmaps.metrics.segmentation import gt_masks
from questmaps.objects.assign import assign_objects
from questmaps.objects.table import ObjectsTable
from questmaps.pipeline.inputs import load_objects, scene_objects, segment_rooms
from questmaps.pipeline.map_scene import renumber
from questmaps.raster.grid import Raster
from questmaps.scene import Scene
from questmaps.segment.types import Segmentation

PROTOCOL = "end-to-end labelled room mAP@0.5 (segmenter -> objects -> assignment -> labeler), v1"
GT_SEGMENTER = "gt"


@dataclass(frozen=True)
class ObjectSource:
    """Where a scene's objects come from: ``kind`` ``gt`` (the scene's objects through the
    tagger, seeded like ``questmaps map``) or ``fused`` (``<folder>/<scene_id>/objects.parquet``,
    the object_map stage's output)."""

    kind: str
    folder: Path | None = None

    def table(self, scene: Scene, *, embedder, seed: int, background: tuple[str, ...] = ()) -> ObjectsTable:
        if self.kind == "gt":
            return scene_objects(scene, embedder=embedder, seed=seed, background=background)
        if self.kind == "fused":
            path = Path(self.folder) / scene.scene_id / "objects.parquet"
            if not path.is_file():
                raise InputError("fused objects table missing (run the object_map stage)", path)
            return load_objects(path, labeler=None, embedder=embedder)
        raise InputError(f"unknown object source {self.kind!r} (gt or fused)")


def scene_rasters(scene: Scene, *, config: Config, rasters_dir: Path | None) -> list[Raster]:
    """The scene's level rasters: read from the rasterize stage's ``rasters_dir`` when given
    (a missing one is an error naming it; the door band is attached from the scene's points),
    else computed with the config's raster settings."""
    from questmaps.raster.scenes import attach_door_band, rasterize_scene, read_scene_rasters

    if rasters_dir is not None:  # the channels are cached; the door band comes from the scan
        return attach_door_band(read_scene_rasters(rasters_dir, scene.scene_id), scene.points)
    return rasterize_scene(scene, **asdict(config.raster))


def _segmenters(config: Config, names: list[str]) -> dict[str, tuple[object, float | None]]:
    from questmaps.segment.build import build_evaluated_segmenter

    return {n: build_evaluated_segmenter(config, n) for n in names if n != GT_SEGMENTER}


def _segment(scene: Scene, rasters: list[Raster], name: str, built: dict) -> list[Segmentation]:
    from questmaps.segment.evaluate import at_threshold
    from questmaps.segment.gt import GTSegmenter

    if name == GT_SEGMENTER:
        seg, threshold = GTSegmenter(rooms=scene.rooms, transitions=scene.transitions), None
    else:
        seg, threshold = built[name]
    return renumber([at_threshold(segment_rooms(seg, r), threshold) for r in rasters])


def _rooms_with_objects(segs: list[Segmentation], table: ObjectsTable, scene: Scene) -> list[RoomObjects]:
    """Each predicted room with the objects the assignment puts in it (as ``questmaps map``)."""
    asg = assign_objects(table.centroids, segmentations=segs, levels=scene.levels)
    captions = table.frame["caption"].astype(str).to_numpy()
    out = []
    for s in segs:
        for r in s.rooms:
            sel = asg.room_id == r.room_id
            out.append(RoomObjects(
                key=f"{scene.scene_id}/{r.room_id}", label="unlabeled", captions=tuple(captions[sel]),
                embeddings=table.embeddings[sel], centroids=table.centroids[sel].astype(np.float32),
                area_m2=float(r.polygon.area)))
    return out


def _levels(scene: Scene, rasters: list[Raster], segs: list[Segmentation], labels: list[str],
            confidences: list[float]) -> list[LabelledLevel]:
    gt_label = {r.room_id: r.label for r in scene.rooms}
    out, k = [], 0
    for raster, seg in zip(rasters, segs):
        gt = gt_masks(scene.rooms, [], raster.grid, level=raster.level, scene_id=scene.scene_id)
        n = len(seg.rooms)
        out.append(LabelledLevel(
            shape=raster.grid.shape, gt_masks=gt.rooms, gt_labels=[gt_label[i] for i in gt.room_ids],
            pred_masks=[r.mask for r in seg.rooms], pred_labels=labels[k:k + n],
            pred_scores=[float(r.score) * c for r, c in zip(seg.rooms, confidences[k:k + n])],
            scene_id=scene.scene_id, level=raster.level))
        k += n
    return out


def evaluate_end_to_end(
    scenes_dir: str | Path,
    *,
    config: Config,
    segmenters: list[str],
    labelers: Mapping[str, object],
    embedder,
    sources: Mapping[str, ObjectSource],
    split: str | None = "test",
    rasters_dir: str | Path | None = None,
    max_scenes: int | None = None,
    progress: bool = True,
) -> dict:
    """Labelled room mAP@0.5 for every (segmenter, labeler, object source) on the scenes of
    ``split`` (see the module doc).

    segmenters: names of ``questmaps.segment.build.EVALUATED`` and ``gt``. labelers: name ->
    a classifier with ``predict_rooms`` (``questmaps.label.registry.load_classifier``).
    embedder: the text embedder of the labelers' space (captions of tables without embeddings).
    sources: name -> ObjectSource. Returns ``{"protocol", "split", "n_scenes", "n_levels",
    "results": [{"segmenter", "labeler", "objects", "map50", "per_class", ...}], "seconds"}``.
    """
    from questmaps.segment.evaluate import scene_list

    folders, _ = scene_list(Path(scenes_dir), split)
    folders = folders[:max_scenes] if max_scenes else folders
    built = _segmenters(config, segmenters)
    levels: dict[tuple[str, str, str], list[LabelledLevel]] = {}
    seconds: dict[str, float] = dict.fromkeys(segmenters, 0.0)
    n_levels = 0
    for folder in track(folders, description="end-to-end evaluation", disable=not progress):
        scene = read_scene(folder)
        rasters = scene_rasters(scene, config=config, rasters_dir=rasters_dir)
        n_levels += len(rasters)
        tables = {s: src.table(scene, embedder=embedder, seed=config.map.tagger_seed,
                               background=config.detections.background) for s, src in sources.items()}
        for seg_name in segmenters:
            t0 = time.perf_counter()
            segs = _segment(scene, rasters, seg_name, built)
            seconds[seg_name] += time.perf_counter() - t0
            for src, table in tables.items():
                rooms = _rooms_with_objects(segs, table, scene)
                for lab_name, clf in labelers.items():
                    res = clf.predict_rooms(rooms) if rooms else None
                    labels = list(res.labels) if res is not None else []
                    conf = [float(v) for v in res.scores] if res is not None else []
                    levels.setdefault((seg_name, lab_name, src), []).extend(
                        _levels(scene, rasters, segs, labels, conf))
    results = []
    for (seg_name, lab_name, src), lvls in levels.items():
        results.append({"segmenter": seg_name, "labeler": lab_name, "objects": src, **labelled_map50(lvls)})
    return {
        "protocol": PROTOCOL,
        "split": split,
        "n_scenes": len(folders),
        "n_levels": n_levels,
        "results": results,
        "segment_seconds": {k: round(v, 2) for k, v in seconds.items()},
    }
