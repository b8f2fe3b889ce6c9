"""Structured3D scenes -> scene folders: rooms (non-Manhattan too), doors, windows, points, frames."""

from __future__ import annotations

import json

import numpy as np
import pytest
from shapely.geometry import Polygon

from questmaps.datasets.importer import import_dataset
from questmaps.datasets.s3d_import import load_s3d_scene, panorama_points
from questmaps.datasets.structured3d import official_split, read_annotation_3d
from questmaps.errors import InputError
from questmaps.io.frames import iter_frames
from questmaps.io.pointcloud import write_points
from questmaps.io.scene_folder import read_scene
from questmaps.raster.scenes import rasterize_scene
from tests.dataset_fixtures import S3D_ROOM_B, annotation_doc, write_s3d_scene


@pytest.fixture
def s3d_root(tmp_path):
    write_s3d_scene(tmp_path / "s3d")
    return tmp_path / "s3d"


def test_rooms_doors_windows(s3d_root, tmp_path):
    rows = import_dataset("structured3d", s3d_root, tmp_path / "out", progress=False)
    assert rows[0]["split"] == "test" and rows[0]["n_frames"] == 2
    s = read_scene(tmp_path / "out" / "scene_03300")
    assert [(r.room_id, r.label) for r in s.rooms] == [(0, "living room"), (1, "kitchen"), (2, "unlabeled")]
    assert s.meta["source_labels"] == {"0": "living room", "1": "kitchen", "2": "balcony"}
    kitchen = s.room(1).polygon  # the non-Manhattan room, in metres
    assert kitchen.equals(Polygon(np.array(S3D_ROOM_B) / 1000.0)) and kitchen.area == pytest.approx(13.2)
    assert s.room(0).polygon.area == pytest.approx(12.0)
    assert s.levels[0].floor_z == 0.0 and s.levels[0].ceiling_z == pytest.approx(2.8)
    # the door between the two rooms joins them and reaches 0.15 m into each
    (t,) = s.transitions
    assert (t.room_a, t.room_b, t.level) == (0, 1, 0)
    assert t.polygon.bounds == pytest.approx((3.85, 1.0, 4.25, 1.9))
    assert t.polygon.intersection(s.room(0).polygon).area > 0 and t.polygon.intersection(kitchen).area > 0
    # the front door and the window are kept
    assert s.meta["exterior_doors"][0]["rooms"] == [1]
    (w,) = s.meta["windows"]
    assert w["rooms"] == [0] and (w["zmin"], w["zmax"]) == (0.9, 2.0)
    assert len(rasterize_scene(s)) == 1
    # objects: the box the renderings show as a sofa (the unseen box has no category)
    (sofa,) = s.objects
    assert (sofa.object_id, sofa.category, sofa.room_id) == (3, "sofa", 0)
    np.testing.assert_allclose(sofa.center, [2.0, 1.5, 0.4])
    np.testing.assert_allclose(sofa.half_extents, [0.9, 0.4, 0.4])


def test_panorama_points(s3d_root):
    s = load_s3d_scene(s3d_root, "scene_03300", voxel_m=0.0)
    assert s.meta["points_source"] == "panoramas"
    assert len(s.points) == 2 * 32 * 60  # 4 of 64 columns are nearer than 500 mm
    r = np.linalg.norm(s.points[: 32 * 60] - np.array([2.0, 1.5, 1.4], np.float32), axis=1)
    np.testing.assert_allclose(r, 1.5, atol=1e-4)
    # a pixel: row 0 looks straight up, the centre column (azimuth 0) along +y
    d = np.full((4, 8), 1000.0)
    p, idx = panorama_points(d, np.zeros(3))
    np.testing.assert_allclose(p[0], [0, 0, 1000], atol=1e-6)
    np.testing.assert_allclose(p[list(idx).index(2 * 8 + 4)], [0, 1000, 0], atol=1e-6)


def test_supplied_point_cloud_in_mm(s3d_root):
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.uniform([0, 0, 0], [8000, 3000, 0], (3000, 3)),
                          rng.uniform([0, 0, 2800], [8000, 3000, 2800], (3000, 3))]).astype(np.float32)
    write_points(s3d_root / "scene_03300" / "point_cloud.ply", pts)
    s = load_s3d_scene(s3d_root, "scene_03300", voxel_m=0.0)
    assert s.meta["points_source"] == "point_cloud.ply" and s.points[:, 2].max() == pytest.approx(2.8, abs=1e-3)


def test_perspective_frames(s3d_root, tmp_path):
    import_dataset("structured3d", s3d_root, tmp_path / "out", progress=False)
    frames = list(iter_frames(tmp_path / "out" / "scene_03300" / "frames"))
    assert [f.id for f in frames] == ["0_0", "1_0"]
    f = frames[0]
    np.testing.assert_allclose(f.pose[:3, 3], [2.0, 1.5, 1.4])
    np.testing.assert_allclose(f.pose[:3, 2], [1, 0, 0], atol=1e-9)  # looks along +x
    np.testing.assert_allclose(f.pose[:3, 1], [0, 0, -1], atol=1e-9)  # image down = world down
    assert f.K[0, 2] == 16 and f.K[0, 0] == pytest.approx(16 / np.tan(0.785398))
    assert np.nanmax(np.abs(f.depth_m - 1.5)) < 1e-6
    assert set(np.unique(f.instances)) == {0, 4} and not frames[1].instances.any()  # id 3 -> 4


def test_official_split():
    assert [official_split(n) for n in ("scene_02999", "scene_03000", "scene_03249", "scene_03250")] == [
        "train", "val", "val", "test"]
    with pytest.raises(InputError, match="not a Structured3D scene name"):
        official_split("room_1")


def test_split_filter(tmp_path):
    write_s3d_scene(tmp_path / "s3d", "scene_00010", perspective=False)
    write_s3d_scene(tmp_path / "s3d", "scene_03300", perspective=False)
    rows = import_dataset("structured3d", tmp_path / "s3d", tmp_path / "out", split="train", progress=False)
    assert [r["scene_id"] for r in rows] == ["scene_00010"] and rows[0]["n_frames"] == 0


def _write(tmp_path, doc):
    p = tmp_path / "annotation_3d.json"
    p.write_text(json.dumps(doc) if not isinstance(doc, str) else doc)
    return p


def _edit(fn):
    doc = annotation_doc()
    fn(doc)
    return doc


@pytest.mark.parametrize("doc,match", [
    ('{"junctions": [\n  {"ID": 0,}', "invalid JSON .* at line 2"),
    (_edit(lambda d: d["planeLineMatrix"].pop()), "planeLineMatrix has .* rows, expected"),
    (_edit(lambda d: d["lineJunctionMatrix"][0].append(0)), "lineJunctionMatrix is not a"),
    (_edit(lambda d: d["semantics"][0].update(type="throne room")), r"semantics\[0\] has unknown type 'throne room'"),
    (_edit(lambda d: d["semantics"][1].update(planeID=[999])), r"semantics\[1\] planeID must list plane indices"),
    (_edit(lambda d: d["junctions"][3].update(ID=7)), r"junctions\[3\] has ID 7"),
    (_edit(lambda d: d.pop("lines")), "missing or non-list 'lines'"),
    (_edit(lambda d: d["semantics"][0].update(planeID=d["semantics"][0]["planeID"][1:])), r"semantics\[0\] \(room 0, living room\) has no floor plane"),
])
def test_malformed_annotation(tmp_path, doc, match):
    with pytest.raises(InputError, match=f"annotation_3d.json: {match}"):
        read_annotation_3d(_write(tmp_path, doc))


def test_open_floor_outline(tmp_path):
    doc = annotation_doc()
    floor = doc["semantics"][1]["planeID"][0]
    first_line = doc["planeLineMatrix"][floor].index(1)
    doc["planeLineMatrix"][floor][first_line] = 0  # the kitchen's outline loses a side
    with pytest.raises(InputError, match=r"semantics\[1\] \(room 1\): its floor lines do not close"):
        read_annotation_3d(_write(tmp_path, doc))


def test_missing_files(tmp_path):
    with pytest.raises(InputError, match="annotation_3d.json not found"):
        read_annotation_3d(tmp_path / "annotation_3d.json")
    (tmp_path / "s3d" / "scene_00001").mkdir(parents=True)
    (tmp_path / "s3d" / "scene_00001" / "annotation_3d.json").write_text(json.dumps(annotation_doc()))
    with pytest.raises(InputError, match="no point_cloud.ply and no 2D_rendering"):
        load_s3d_scene(tmp_path / "s3d", "scene_00001")
    write_s3d_scene(tmp_path / "s3d", "scene_00002")
    (tmp_path / "s3d" / "scene_00002" / "2D_rendering" / "1" / "panorama" / "camera_xyz.txt").unlink()
    with pytest.raises(InputError, match="camera_xyz.txt: camera file not found"):
        load_s3d_scene(tmp_path / "s3d", "scene_00002")


def test_scene_without_rooms(s3d_root):
    ann = s3d_root / "scene_03300" / "annotation_3d.json"
    doc = json.loads(ann.read_text())
    doc["semantics"] = []
    ann.write_text(json.dumps(doc))
    s = load_s3d_scene(s3d_root, "scene_03300")
    assert s.rooms == [] and s.transitions == [] and s.levels[0].ceiling_z is None and len(s.points) > 0


def test_bad_junction_coordinates(tmp_path):
    doc = annotation_doc()
    for j in doc["junctions"]:
        j["coordinate"] = j["coordinate"][:2]
    with pytest.raises(InputError, match="junction coordinates must be 3 finite numbers each"):
        read_annotation_3d(_write(tmp_path, doc))


def test_malformed_boxes(s3d_root):
    boxes = s3d_root / "scene_03300" / "bbox_3d.json"
    boxes.write_text(json.dumps([{"ID": 3, "basis": [[1, 0, 0]], "coeffs": [1, 1, 1], "centroid": [0, 0, 0]}]))
    with pytest.raises(InputError, match="bbox_3d.json: box 0: needs ID, basis"):
        load_s3d_scene(s3d_root, "scene_03300")
    boxes.write_text("[")
    with pytest.raises(InputError, match="bbox_3d.json: invalid JSON"):
        load_s3d_scene(s3d_root, "scene_03300")
    boxes.write_text("[]")
    assert load_s3d_scene(s3d_root, "scene_03300").objects == []


def test_voxel_downsample_keeps_one_point_per_voxel():
    from questmaps.datasets.s3d_import import voxel_downsample

    pts = np.array([[0.01, 0.01, 0.01], [0.015, 0.012, 0.0], [0.5, 0.5, 0.5], [-0.3, 0.01, 0.01]], np.float32)
    cols = np.arange(12, dtype=np.uint8).reshape(4, 3)
    p, c = voxel_downsample(pts, cols, 0.1)
    np.testing.assert_array_equal(p, pts[[0, 2, 3]])
    np.testing.assert_array_equal(c, cols[[0, 2, 3]])


def test_ray_depth_option(s3d_root, tmp_path):
    import_dataset("structured3d", s3d_root, tmp_path / "z", progress=False)
    import_dataset("structured3d", s3d_root, tmp_path / "ray", perspective_depth="ray", progress=False)
    fz = next(iter_frames(tmp_path / "z" / "scene_03300" / "frames"))
    fr = next(iter_frames(tmp_path / "ray" / "scene_03300" / "frames"))
    assert fr.depth_m[12, 16] == pytest.approx(fz.depth_m[12, 16], abs=2e-3)  # the centre ray is the axis
    assert fr.depth_m[0, 0] < fz.depth_m[0, 0] - 0.1  # a corner ray is longer than its z
