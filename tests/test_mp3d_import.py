"""Matterport3D scans -> scene folders: two levels, rooms, doorways, objects, frames, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from shapely.geometry import Point

from questmaps.datasets.door_annotations import (
    annotation_path,
    derive_annotations,
    write_annotations,
)
from questmaps.datasets.importer import import_dataset
from questmaps.datasets.matterport3d import read_house
from questmaps.datasets.mp3d_frames import read_camera_conf
from questmaps.datasets.mp3d_import import load_mp3d_scan
from questmaps.errors import InputError
from questmaps.io.frames import iter_frames
from questmaps.io.scene_folder import read_scene
from questmaps.levels import split_levels
from questmaps.raster.scenes import rasterize_scene
from tests.dataset_fixtures import house_text, write_mp3d_scan


@pytest.fixture
def mp_root(tmp_path):
    write_mp3d_scan(tmp_path / "mp")
    return tmp_path / "mp"


def test_two_level_house_imports(mp_root, tmp_path):
    rows = import_dataset("matterport3d", mp_root, tmp_path / "out", density=50, frame_stride=1, progress=False)
    assert rows[0]["scene_id"] == "mpA" and rows[0]["n_levels"] == 2 and rows[0]["n_frames"] == 2
    s = read_scene(tmp_path / "out" / "mpA")
    assert [(lv.floor_z, lv.ceiling_z) for lv in s.levels] == [(0.0, 2.6), (3.0, 5.5)]
    assert [(r.room_id, r.level, r.label) for r in s.rooms] == [
        (0, 0, "bedroom"), (1, 0, "kitchen"), (2, 1, "office"), (3, 1, "staircase"), (4, 1, "unlabeled")]
    assert s.meta["region_codes"]["4"] == "y" and s.meta["transitions_source"] == "portals"
    # portals as doorways: each polygon reaches into both rooms it joins
    pairs = {(t.room_a, t.room_b): t for t in s.transitions}
    assert set(pairs) == {(0, 1), (2, 3), (1, 3)}
    assert pairs[(1, 3)].kind == "stairs" and pairs[(0, 1)].level == 0 and pairs[(2, 3)].level == 1
    for t in s.transitions:
        if t.kind != "stairs":
            assert t.polygon.intersects(s.room(t.room_a).polygon) and t.polygon.intersects(s.room(t.room_b).polygon)
    # objects in the right rooms (structure classes left out)
    assert [(o.category, o.room_id, o.level) for o in s.objects] == [("bed", 0, 0), ("cabinet", 1, 0), ("table", 2, 1)]
    for o in s.objects:
        assert s.room(o.room_id).polygon.contains(Point(o.center[:2]))
    # points on both storeys, at the requested density (area of the five box meshes)
    idx = split_levels(s.points, s.levels)
    assert all(len(i) > 100 for i in idx)
    area = sum(2 * ((x1 - x0) * (y1 - y0) + (x1 - x0) * h + (y1 - y0) * h)
               for x0, y0, x1, y1, h in [(0, 0, 4, 5, 2.6), (4.2, 0, 10, 5, 2.6), (0, 0, 5, 5, 2.5),
                                         (5.2, 0, 7, 3, 2.5), (7.2, 0, 9, 3, 2.5)])
    assert len(s.points) == pytest.approx(50 * area, rel=0.01) and s.colors is not None
    rasters = rasterize_scene(s)
    assert len(rasters) == 2 and all(r.density.max() > 0 for r in rasters)


def test_frames_keep_pose_depth_and_intrinsics(mp_root, tmp_path):
    import_dataset("matterport3d", mp_root, tmp_path / "out", density=20, frame_stride=1, progress=False)
    frames = list(iter_frames(tmp_path / "out" / "mpA" / "frames"))
    assert [f.id for f in frames] == ["pano0_i1_0", "pano1_i1_1"]
    f = frames[0]
    assert f.color.shape == (24, 32, 3) and np.isnan(f.depth_m[0, 0])
    assert np.nanmax(np.abs(f.depth_m - 1.0)) < 1e-3
    np.testing.assert_allclose(f.K, [[30, 0, 16], [0, 30, 12], [0, 0, 1]])
    # OpenGL -> OpenCV: the optical axis (z) looks along world +x, image down (y) is world -z
    np.testing.assert_allclose(f.pose[:3, 2], [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(f.pose[:3, 1], [0, 0, -1], atol=1e-9)
    # the centre pixel back-projects 1 m in front of the camera, onto the bedroom wall
    p = f.pose[:3, :3] @ np.array([0.0, 0.0, f.depth_m[12, 16]]) + f.pose[:3, 3]
    np.testing.assert_allclose(p, [4.0, 2.5, 1.5], atol=1e-3)


def test_house_mesh_instead_of_region_meshes(tmp_path):
    write_mp3d_scan(tmp_path / "mp", house_mesh=True, frames=False)
    s = load_mp3d_scan(tmp_path / "mp", "mpA", density=20)
    assert len(s.points) > 1000 and len(s.levels) == 2


def test_annotations_replace_portals(mp_root, tmp_path):
    house = read_house(mp_root / "mpA" / "house_segmentations" / "mpA.house")
    doc = derive_annotations(house)
    doc["features"][0]["properties"]["status"] = "deleted"  # a portal that is no doorway
    doc["features"].append({"type": "Feature", "id": "hand-1",
                            "geometry": {"type": "Polygon", "coordinates": [[[3.8, 4.0], [4.4, 4.0], [4.4, 4.8], [3.8, 4.8], [3.8, 4.0]]]},
                            "properties": {"level": 0, "regions": [0, 1], "kind": "door_open", "origin": "hand",
                                           "portal": None, "has_lintel": True, "status": "ok"}})
    ann = tmp_path / "ann"
    write_annotations(doc, annotation_path(ann, "mpA"))
    import_dataset("matterport3d", mp_root, tmp_path / "out", density=10, frames=False, annotations=ann, progress=False)
    s = read_scene(tmp_path / "out" / "mpA")
    assert s.meta["transitions_source"] == "annotations" and s.meta["annotations_revision"] == 1
    kinds = sorted((t.room_a, t.room_b, t.kind) for t in s.transitions)
    assert kinds == [(0, 1, "door_open"), (1, 3, "stairs"), (2, 3, "opening")]
    hand = next(t for t in s.transitions if t.kind == "door_open")
    assert hand.polygon.bounds == pytest.approx((3.8, 4.0, 4.4, 4.8))


def _replace_line(path, prefix, new):
    lines = path.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith(prefix))
    lines[k] = new
    path.write_text("\n".join(lines) + "\n")
    return k + 1


def test_unknown_label_and_inconsistent_counts(mp_root):
    house = mp_root / "mpA" / "house_segmentations" / "mpA.house"
    n = _replace_line(house, "R 1 ", "R 1 0 0 0 Q  7 2.5 0  4.2 0 0 10 5 2.6  2.6 0 0 0 0")
    with pytest.raises(InputError, match=rf"mpA.house: line {n}: unknown region label 'Q'"):
        load_mp3d_scan(mp_root, "mpA", density=10)
    house.write_text(house_text().replace("O 3 1 3", "O 3 9 3"))
    with pytest.raises(InputError, match=r"line \d+: object's region 9 does not exist"):
        load_mp3d_scan(mp_root, "mpA", density=10)
    house.write_text("\n".join(line for line in house_text().splitlines() if not line.startswith("P 2 ")) + "\n")
    with pytest.raises(InputError, match=r"line 2: H record announces 3 portals but the file has 2"):
        load_mp3d_scan(mp_root, "mpA", density=10)


def test_missing_files(tmp_path):
    write_mp3d_scan(tmp_path / "mp", frames=False)
    for p in (tmp_path / "mp" / "mpA" / "region_segmentations").iterdir():
        p.unlink()
    with pytest.raises(InputError, match="no mesh"):
        load_mp3d_scan(tmp_path / "mp", "mpA", density=10)
    with pytest.raises(InputError, match="no house_segmentations/other.house"):
        load_mp3d_scan(tmp_path / "mp", "other", density=10)
    with pytest.raises(InputError, match="1 scene"):
        import_dataset("matterport3d", tmp_path / "mp", tmp_path / "o", scenes=["other"], progress=False)


def test_empty_dataset_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no matterport3d scenes"):
        import_dataset("matterport3d", tmp_path / "empty", tmp_path / "o", progress=False)


def test_corrupt_mesh(tmp_path):
    write_mp3d_scan(tmp_path / "mp", frames=False)
    (tmp_path / "mp" / "mpA" / "region_segmentations" / "region2.ply").write_bytes(b"ply\nformat ascii 1.0\nend")
    with pytest.raises(InputError, match="region2.ply"):
        load_mp3d_scan(tmp_path / "mp", "mpA", density=10)


@pytest.mark.parametrize("edit,match", [
    (lambda t: t.replace("n_images 2", "n_images 3"), "n_images says 3 but the file has 2 scan lines"),
    (lambda t: t.replace("intrinsics_matrix 30 0 16  0 30 12  0 0 1", "intrinsics_matrix 30 0 16"), "line 5: intrinsics_matrix needs 9 numbers"),
    (lambda t: t.replace("intrinsics_matrix", "intrinsic_matrix"), "line 5: unknown or malformed command"),
    (lambda t: t.replace(" 0 0 0 1\n", " 0 0 x 1\n", 1), "line 6: expected 16 numbers"),
])
def test_malformed_conf(mp_root, edit, match):
    conf = mp_root / "mpA" / "undistorted_camera_parameters" / "mpA.conf"
    conf.write_text(edit(conf.read_text()))
    with pytest.raises(InputError, match=match):
        read_camera_conf(conf)


def test_missing_depth_image(mp_root, tmp_path):
    (mp_root / "mpA" / "undistorted_depth_images" / "pano1_d1_1.png").unlink()
    with pytest.raises(InputError, match="pano1_d1_1.png: depth image not found"):
        import_dataset("matterport3d", mp_root, tmp_path / "out", density=10, frame_stride=1, progress=False)


def test_scenes_table(mp_root, tmp_path):
    import_dataset("matterport3d", mp_root, tmp_path / "out", density=10, frames=False, progress=False)
    import pyarrow.parquet as pq

    t = pq.read_table(tmp_path / "out" / "scenes.parquet")
    assert t.column_names[:3] == ["scene_id", "split", "source"]
    assert t.to_pylist()[0]["split"] == "train" and t.to_pylist()[0]["n_rooms"] == 5
    params = json.loads((tmp_path / "out" / "import_params.json").read_text())
    assert params["kind"] == "matterport3d" and params["density"] == 10


def test_rerun_keeps_unchanged_scenes(mp_root, tmp_path):
    out, ann = tmp_path / "out", tmp_path / "ann"
    kw = {"density": 10, "frames": False, "annotations": ann, "progress": False}
    first = import_dataset("matterport3d", mp_root, out, **kw)
    stamp = (out / "mpA" / "points.npz").stat().st_mtime_ns
    assert import_dataset("matterport3d", mp_root, out, **kw) == first
    assert (out / "mpA" / "points.npz").stat().st_mtime_ns == stamp
    # a new annotation file re-imports the scan; so does another density
    house = read_house(mp_root / "mpA" / "house_segmentations" / "mpA.house")
    doc = derive_annotations(house)
    doc["features"] = doc["features"][:1]
    write_annotations(doc, annotation_path(ann, "mpA"))
    (row,) = import_dataset("matterport3d", mp_root, out, **kw)
    assert row["n_transitions"] == 1 and row["transitions_source"] == "annotations"
    assert (out / "mpA" / "points.npz").stat().st_mtime_ns == stamp  # only the doorways rewritten
    s = read_scene(out / "mpA")
    assert len(s.transitions) == 1 and s.meta["transitions_source"] == "annotations"
    annotation_path(ann, "mpA").unlink()  # back to the portals
    (row,) = import_dataset("matterport3d", mp_root, out, **kw)
    assert row["n_transitions"] == 3 and read_scene(out / "mpA").meta["transitions_source"] == "portals"
    (row,) = import_dataset("matterport3d", mp_root, out, **(kw | {"density": 20}))
    assert row["n_points"] > first[0]["n_points"]


def test_annotations_of_unknown_regions_or_another_scan(mp_root, tmp_path):
    house = read_house(mp_root / "mpA" / "house_segmentations" / "mpA.house")
    doc = derive_annotations(house)
    doc["features"][0]["properties"]["regions"] = [0, 42]
    write_annotations(doc, annotation_path(tmp_path / "ann", "mpA"))
    with pytest.raises(InputError, match=r"mpA.geojson: feature 0 \(portal-0\): region\(s\) \[42\]"):
        load_mp3d_scan(mp_root, "mpA", density=5, annotations_dir=tmp_path / "ann")
    doc = derive_annotations(house) | {"scan": "other"}
    write_annotations(doc, annotation_path(tmp_path / "ann", "mpA"))
    with pytest.raises(InputError, match="annotations are of scan 'other', not 'mpA'"):
        load_mp3d_scan(mp_root, "mpA", density=5, annotations_dir=tmp_path / "ann")


def test_frames_agree_with_the_cloud(mp_root, tmp_path):
    """The OpenGL -> OpenCV pose flip puts the frames' depth on the sampled walls; without it the
    depth lands metres away."""
    from questmaps.datasets.frame_check import frames_cloud_error

    (row,) = import_dataset("matterport3d", mp_root, tmp_path / "out", density=100, frame_stride=1, progress=False)
    assert row["frames_error_m"] < 0.05
    conf = mp_root / "mpA" / "undistorted_camera_parameters" / "mpA.conf"
    # the same cameras as OpenCV poses (no flip): a wrong convention
    lines = conf.read_text().splitlines()
    fixed = []
    for line in lines:
        if line.startswith("scan "):
            f = line.split()
            m = np.array(f[3:], float).reshape(4, 4) @ np.diag([1.0, -1.0, -1.0, 1.0])
            line = " ".join(f[:3] + [f"{v:g}" for v in m.reshape(-1)])
        fixed.append(line)
    conf.write_text("\n".join(fixed) + "\n")
    import_dataset("matterport3d", mp_root, tmp_path / "bad", density=100, frame_stride=1, progress=False)
    assert frames_cloud_error(tmp_path / "bad" / "mpA") > 0.5
