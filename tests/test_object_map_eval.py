"""Frames folder -> objects table (build_object_map), objects -> rooms, and the object-map scores."""

from __future__ import annotations

import numpy as np
import pytest
from object_fixtures import TWO_BOXES, class_feature, gt_boxes, render_frames
from shapely.geometry import box as rect

from questmaps.config import ObjectMapConfig
from questmaps.errors import InputError
from questmaps.io.frames import write_frames
from questmaps.objects.boxes import OrientedBox
from questmaps.objects.evaluate import (
    association_accuracy,
    caption_names,
    evaluate_object_map,
    match_boxes,
    visible_object_ids,
)
from questmaps.objects.export import build_object_map
from questmaps.objects.masks import ProvidedMaskGenerator
from questmaps.objects.records import POINTS_NAME, make_records, read_object_points
from questmaps.objects.rooms import assign_records, gt_room_segmentations, room_id_map
from questmaps.objects.table import read_objects_table
from questmaps.scene import Level, ObjectGT, RoomGT


class SourceFeatures:
    """Features by instance id: the category's axis (what a perfect embedder would give)."""

    name, dim = "fake-classes", 16

    def features(self, frame, masks):
        ids = [int(src) for _, _, src in masks]
        feats = np.stack([class_feature(i - 1, self.dim) for i in ids]) if ids else np.zeros((0, self.dim))
        return feats.astype(np.float32), [TWO_BOXES[i - 1][0] for i in ids]


def _gt_objects(room_ids=(0, 1)) -> list[ObjectGT]:
    return [ObjectGT(i, room_ids[i], 0, cat, b.center, b.axes, b.extent / 2)
            for i, ((cat, *_), b) in enumerate(zip(TWO_BOXES, gt_boxes()))]


# --- build_object_map ----------------------------------------------------------------------------

def test_frames_folder_becomes_an_objects_table(tmp_path):
    folder = write_frames(tmp_path / "scene" / "frames", render_frames(n_views=6))
    out = tmp_path / "objects.parquet"
    result = build_object_map(tmp_path / "scene", mask_generator=ProvidedMaskGenerator(),
                              feature_extractor=SourceFeatures(), config=ObjectMapConfig(), out=out,
                              levels=[Level(0, 0.0, 2.6)], progress=False)
    assert folder.name == "frames" and result.frames.read == 6
    table = read_objects_table(out, expected_dim=16, expected_embedder="fake-classes")
    assert sorted(table.frame["caption"]) == ["chair", "table"]
    assert list(table.frame["detections"]) == [6, 6] and list(table.frame["level"]) == [0, 0]
    points = read_object_points(tmp_path / POINTS_NAME)
    assert [len(points[i]) for i in range(2)] == list(table.frame["n_points"])
    scores = evaluate_object_map(result.records.boxes, result.records.captions, _gt_objects())
    assert scores["precision"] == scores["recall"] == 1.0 and scores["caption_accuracy"] == 1.0


def test_frames_without_objects_give_an_empty_table(tmp_path):
    frames = render_frames(n_views=3)
    for f in frames:
        f.instances[:] = 0
    write_frames(tmp_path / "frames", frames)
    result = build_object_map(tmp_path / "frames", mask_generator=ProvidedMaskGenerator(),
                              feature_extractor=SourceFeatures(), out=tmp_path / "o.parquet", progress=False)
    assert len(result.records) == 0
    assert len(read_objects_table(tmp_path / "o.parquet", expected_dim=16)) == 0


def test_not_a_frames_folder_is_refused(tmp_path):
    with pytest.raises(InputError, match="frames.json"):
        build_object_map(tmp_path, mask_generator=ProvidedMaskGenerator(), feature_extractor=SourceFeatures(),
                         progress=False)


# --- rooms ---------------------------------------------------------------------------------------

def test_objects_go_to_the_gt_room_that_holds_them_or_the_nearest():
    rooms = [RoomGT(0, 0, "kitchen", rect(0, -1, 2, 1)), RoomGT(1, 0, "bedroom", rect(-2, -1, 0, 1)),
             RoomGT(2, 1, "office", rect(0, -1, 2, 1))]
    segs = gt_room_segmentations(rooms)
    assert [s.level for s in segs] == [0, 1] and segs[0].rooms[0].mask.any()
    boxes = [OrientedBox.from_yaw(c, [0.2, 0.2, 0.2]) for c in ([1, 0, 0.5], [-1, 0, 0.5], [0.5, 3, 0.5], [1, 0, 3.5])]
    recs = make_records(captions=["a"] * 4, embeddings=np.eye(4, 4), boxes=boxes)
    levels = [Level(0, 0.0, 2.6), Level(1, 3.0, 5.6)]
    out, how = assign_records(recs, segmentations=segs, levels=levels)
    assert list(out.room_ids) == [0, 1, 0, 2]  # (0.5, 3) lies outside: the kitchen's cells are nearest
    assert list(how.inside) == [True, True, False, True] and list(out.levels) == [0, 0, 0, 1]
    assert gt_room_segmentations([]) == []
    shifted = [RoomGT(10, 0, "x", rect(0.1, -1, 2, 1)), RoomGT(11, 0, "y", rect(5, 5, 6, 6))]
    assert room_id_map(gt_room_segmentations(shifted), rooms) == {10: 0}
    empty, _ = assign_records(make_records(captions=[], embeddings=np.zeros((0, 4)), boxes=[], dim=4),
                              segmentations=segs)
    assert len(empty.room_ids) == 0


# --- scores --------------------------------------------------------------------------------------

def test_scores_count_matches_captions_and_rooms():
    gt = _gt_objects(room_ids=(5, 6))
    table, chair = gt_boxes()
    shifted = OrientedBox(table.center + [0.1, 0, 0], table.axes, table.extent)
    far = OrientedBox.from_yaw([9, 9, 0.5], [1, 1, 1])
    s = evaluate_object_map([shifted, far, chair], ["grey desk", "lamp", "armchair"], gt,
                            pred_room_ids=[5, 5, 7])
    assert s["matched"] == 2 and s["precision"] == pytest.approx(2 / 3) and s["recall"] == 1.0
    assert 0.7 < s["mean_iou"] < 1.0
    assert s["caption_accuracy"] == pytest.approx(caption_names("grey desk", "table") * 0.5
                                                  + caption_names("armchair", "chair") * 0.5)
    assert s["association_accuracy"] == 0.5
    s = evaluate_object_map([shifted, chair], ["table", "chair"], gt, pred_room_ids=[10, 11], room_map={10: 5, 11: 6})
    assert s["association_accuracy"] == 1.0 and s["caption_accuracy"] == 1.0


def test_recall_over_the_objects_the_frames_show():
    gt = _gt_objects()
    inst = np.zeros((4, 8), np.uint16)
    inst[:, :3] = 1  # object 0: 12 pixels, of which 4 without depth
    inst[0, 7] = 2  # object 1: one pixel
    depth = np.ones((4, 8), np.float32)
    depth[:, 0] = np.nan
    assert visible_object_ids([(inst, depth)], min_px=8) == {0}
    assert visible_object_ids([(inst, depth)], min_px=9) == set()
    assert visible_object_ids([(inst, depth), (inst, np.ones_like(depth))], min_px=1) == {0, 1}
    assert visible_object_ids([], min_px=1) == set()
    table, chair = gt_boxes()
    s = evaluate_object_map([table], ["table"], gt, visible_ids={0})
    assert s["recall"] == 0.5 and s["recall_visible"] == 1.0 and s["n_visible"] == 1.0
    s = evaluate_object_map([chair], ["chair"], gt, visible_ids={0})
    assert s["recall"] == 0.5 and s["recall_visible"] == 0.0
    s = evaluate_object_map([table], ["table"], gt, visible_ids=set())
    assert np.isnan(s["recall_visible"]) and "recall_visible" not in evaluate_object_map([table], ["t"], gt)


def test_caption_names_category_synonyms_not_near_misses():
    assert caption_names("sofa", "sofa") and caption_names("Grey Couch", "sofa")
    assert not caption_names("bench", "sofa") and not caption_names("", "sofa")
    assert caption_names("widget", "widget") and not caption_names("big widget", "widget")


def test_empty_maps_score_nan_not_perfect():
    s = evaluate_object_map([], [], _gt_objects())
    assert s["recall"] == 0.0 and np.isnan(s["precision"])
    s = evaluate_object_map([], [], [])
    assert np.isnan(s["recall"]) and np.isnan(s["precision"])
    assert match_boxes([], gt_boxes())[0].shape == (0, 2)
    assert np.isnan(association_accuracy([], []))
    with pytest.raises(ValueError):
        evaluate_object_map(gt_boxes(), ["a"], [])
    with pytest.raises(ValueError):
        association_accuracy([1], [1, 2])


def test_scene_folder_with_frames_maps_its_objects(tmp_path):
    from map_fakes import WordEmbedder

    from questmaps.io.scene_folder import write_scene
    from questmaps.objects.detect_config import CaptionOptions, DetectConfig
    from questmaps.objects.export import object_map_for_folder
    from questmaps.scene import Scene

    scene = Scene("two", np.zeros((10, 3), np.float32), levels=[Level(0, 0.0, 2.6)], objects=_gt_objects())
    folder = write_scene(scene, tmp_path / "two")
    write_frames(folder / "frames", render_frames(n_views=6))
    clean = CaptionOptions(wrong_rate=0.0, near_miss_rate=0.0, attribute_rate=0.0)
    result = object_map_for_folder(folder, detect=DetectConfig(masks="provided", features="caption", caption=clean),
                                   embedder=WordEmbedder(), out=tmp_path / "o.parquet", progress=False)
    table = read_objects_table(tmp_path / "o.parquet", expected_embedder="fake-words")
    assert len(table) == 2 and sorted(result.records.source_ids) == [1, 2]
    scores = evaluate_object_map(result.records.boxes, result.records.captions, scene.objects)
    assert scores["recall"] == 1.0
