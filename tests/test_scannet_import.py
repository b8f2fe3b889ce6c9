"""ScanNet scans -> scene folders: aligned points, one level, instance boxes, exported frames."""

from __future__ import annotations

import json

import numpy as np
import pytest

from questmaps.datasets.importer import import_dataset
from questmaps.datasets.scannet import load_scannet_scene, read_axis_alignment
from questmaps.errors import InputError
from questmaps.io.frames import iter_frames
from questmaps.io.scene_folder import read_scene
from questmaps.raster.scenes import rasterize_scene
from tests.dataset_fixtures import write_scannet_scene


@pytest.fixture
def sn_root(tmp_path):
    write_scannet_scene(tmp_path / "sn")
    return tmp_path / "sn"


def test_scan_imports(sn_root, tmp_path):
    (sn_root / "scannetv2_val.txt").write_text("scene0000_00\n")
    rows = import_dataset("scannet", sn_root, tmp_path / "out", frame_stride=1, progress=False)
    assert rows[0]["split"] == "val" and rows[0]["n_rooms"] == 0 and rows[0]["n_frames"] == 2
    s = read_scene(tmp_path / "out" / "scene0000_00")
    # axis alignment (+1, +2, 0) applied
    np.testing.assert_allclose(s.points.min(axis=0), [1.0, 2.0, -0.02], atol=1e-6)
    assert s.levels[0].floor_z == pytest.approx(0.0, abs=0.02) and s.levels[0].ceiling_z is None
    (chair,) = s.objects  # the floor group is structure: left out
    assert chair.category == "chair"  # office chair -> mpcat40 through the label table
    np.testing.assert_allclose(chair.center, [2.25, 3.2, 0.45], atol=1e-5)
    np.testing.assert_allclose(sorted(chair.half_extents), [0.2, 0.25, 0.45], atol=1e-5)
    assert len(rasterize_scene(s)) == 1


def test_exported_frames(sn_root, tmp_path):
    import_dataset("scannet", sn_root, tmp_path / "out", frame_stride=1, progress=False)
    frames = list(iter_frames(tmp_path / "out" / "scene0000_00" / "frames"))
    assert [f.id for f in frames] == ["000000", "000002"]  # frame 1 has an invalid (-inf) pose
    f = frames[1]
    assert f.color.shape == (15, 20, 3)  # colour resized to the depth image
    np.testing.assert_allclose(f.pose[:3, 3], [4.0, 3.5, 1.2])  # (3, 1.5, 1.2) + the alignment
    np.testing.assert_allclose(f.K, [[20, 0, 10], [0, 20, 7.5], [0, 0, 1]])
    assert np.nanmax(np.abs(f.depth_m - 1.2)) < 1e-6


def test_without_annotations_or_frames(tmp_path):
    write_scannet_scene(tmp_path / "sn", instances=False, frames=False)
    rows = import_dataset("scannet", tmp_path / "sn", tmp_path / "out", progress=False)
    assert rows[0]["n_objects"] == 0 and rows[0]["n_frames"] == 0 and rows[0]["split"] == "unsplit"


def test_inconsistent_segments(sn_root):
    d = sn_root / "scans" / "scene0000_00"
    segs = d / "scene0000_00_vh_clean_2.0.010000.segs.json"
    segs.write_text(json.dumps({"segIndices": [0, 1, 2]}))
    with pytest.raises(InputError, match="segs.json: segIndices has 3 entries but scene0000_00_vh_clean_2.ply has"):
        load_scannet_scene(sn_root, "scene0000_00")
    segs.write_text("{nope")
    with pytest.raises(InputError, match=r"segs.json: invalid JSON .* at line 1"):
        load_scannet_scene(sn_root, "scene0000_00")
    segs.unlink()
    with pytest.raises(InputError, match="aggregation.json needs scene0000_00_vh_clean_2.0.010000.segs.json"):
        load_scannet_scene(sn_root, "scene0000_00")


def test_bad_metadata_and_missing_mesh(sn_root, tmp_path):
    meta = sn_root / "scans" / "scene0000_00" / "scene0000_00.txt"
    meta.write_text("sceneType = x\naxisAlignment = 1 0 0\n")
    with pytest.raises(InputError, match=r"scene0000_00.txt: line 2: axisAlignment has 3 numbers"):
        read_axis_alignment(meta)
    with pytest.raises(InputError, match="no scene0001_00_vh_clean_2.ply"):
        load_scannet_scene(sn_root, "scene0001_00")
    pose = sn_root / "scans" / "scene0000_00" / "exported" / "pose" / "2.txt"
    pose.write_text("1 0 0\n")
    meta.write_text("sceneType = x\n")
    with pytest.raises(InputError, match=r"2.txt: expected 16 numbers \(4x4\), got 3"):
        import_dataset("scannet", sn_root, tmp_path / "out", frame_stride=1, progress=False)


def test_empty_aggregation(sn_root):
    agg = sn_root / "scans" / "scene0000_00" / "scene0000_00.aggregation.json"
    agg.write_text(json.dumps({"sceneId": "scene0000_00", "segGroups": []}))
    assert load_scannet_scene(sn_root, "scene0000_00").objects == []
    agg.write_text(json.dumps({"segGroups": [{"label": "chair"}]}))
    with pytest.raises(InputError, match=r"aggregation.json: segGroups\[0\] needs label and segments"):
        load_scannet_scene(sn_root, "scene0000_00")


def test_frames_carry_instances_for_the_object_map(sn_root, tmp_path):
    from questmaps.config import ObjectMapConfig
    from questmaps.objects.export import build_object_map
    from questmaps.objects.features import CaptionFeatureExtractor
    from questmaps.objects.masks import RenderMaskGenerator
    from tests.labeler_fixtures import HashEmbedder

    import_dataset("scannet", sn_root, tmp_path / "out", frame_stride=1, progress=False)
    scene_dir = tmp_path / "out" / "scene0000_00"
    frames = list(iter_frames(scene_dir / "frames"))
    assert all(f.instances.shape == (15, 20) for f in frames)
    assert set(np.unique(frames[0].instances)) == {0, 2}  # chair: objectId 1 -> 2
    s = read_scene(scene_dir)
    result = build_object_map(
        scene_dir,
        mask_generator=RenderMaskGenerator(miss_small_rate=0, partial_rate=0, split_rate=0, merge_rate=0),
        feature_extractor=CaptionFeatureExtractor(categories={o.object_id + 1: o.category for o in s.objects},
                                                  embedder=HashEmbedder(), wrong_rate=0.0),
        config=ObjectMapConfig(min_detections=1), progress=False)
    # one detection per frame (the fixture's frames see the chair mask at unrelated places)
    assert result.detect.kept == 2 and {o.caption for o in result.object_map.objects} == {"chair"}
