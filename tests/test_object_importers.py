"""Objects into the objects table: fused maps, ConceptGraphs saves, ScanNet instances, box tables."""

from __future__ import annotations

import gzip
import pickle

import numpy as np
import pandas as pd
import pytest
from dataset_fixtures import write_scannet_scene
from map_fakes import WordEmbedder

from questmaps.errors import InputError
from questmaps.objects.boxes import OrientedBox, box_iou_matrix
from questmaps.objects.importers import (
    read_box_table,
    read_conceptgraphs_map,
    read_scannet_instances,
)
from questmaps.objects.records import (
    POINTS_NAME,
    make_records,
    read_object_points,
    table_boxes,
    write_object_points,
    write_object_records,
)
from questmaps.objects.table import read_objects_table


@pytest.fixture
def embedder() -> WordEmbedder:
    return WordEmbedder()


def _cg_object(centre, size, name, dim=8, n_det=4, seed=0):
    rng = np.random.default_rng(seed)
    box = OrientedBox.from_yaw(centre, size, 0.4)
    pts = box.center + (rng.uniform(-0.5, 0.5, (200, 3)) * box.extent) @ box.axes.T
    return {
        "pcd_np": pts, "bbox_np": box.corners()[np.random.default_rng(seed).permutation(8)],
        "pcd_color_np": np.zeros_like(pts), "clip_ft": rng.normal(size=dim).astype(np.float32),
        "class_name": [name, name, "thing"], "class_id": [1, 1, 2], "num_detections": n_det,
        "n_points": [200], "inst_color": np.array([0.1, 0.2, 0.3]),
    }


class HydraConfig:  # stands for the omegaconf config a real save holds
    def __init__(self):
        self.voxel = 0.025


def _write_cg(path, objects, **extra):
    path.parent.mkdir(parents=True, exist_ok=True)
    with gzip.open(path, "wb") as fh:
        pickle.dump({"objects": objects, "bg_objects": None, "cfg": HydraConfig(), "class_names": ["a"], **extra}, fh)
    return path


# --- records, table, points --------------------------------------------------------------------

def test_records_round_trip_through_the_objects_table(tmp_path, embedder):
    boxes = [OrientedBox.from_yaw([1, 2, 0.5], [1, 0.5, 1], 0.3), OrientedBox.from_yaw([0, 0, 1], [2, 2, 2])]
    pts = [np.zeros((5, 3), np.float32), np.ones((3, 3), np.float32)]
    recs = make_records(captions=["bed", "lamp"], embeddings=embedder.encode(["bed", "lamp"]), boxes=boxes,
                        detections=[4, 7], source_ids=[3, -1], points=pts)
    out = write_object_records(recs, tmp_path / "objects.parquet", embedder=embedder.name)
    table = read_objects_table(out, expected_dim=64)
    assert list(table.frame["caption"]) == ["bed", "lamp"]
    assert list(table.frame["detections"]) == [4, 7] and list(table.frame["n_points"]) == [5, 3]
    assert list(table.frame["source_id"]) == [3, -1] and list(table.frame["room_id"]) == [-1, -1]
    back = table_boxes(table)
    assert np.allclose(np.diag(box_iou_matrix(back, boxes)), 1.0, atol=1e-5)
    points = read_object_points(tmp_path / POINTS_NAME)
    assert set(points) == {0, 1} and points[1].shape == (3, 3)
    assert np.allclose(table.centroids, [[1, 2, 0.5], [0, 0, 1]])


def test_empty_records_write_an_empty_table(tmp_path, embedder):
    recs = make_records(captions=[], embeddings=np.zeros((0, 64)), boxes=[], points=[], dim=64)
    out = write_object_records(recs, tmp_path / "objects.parquet", embedder=embedder.name)
    table = read_objects_table(out)
    assert len(table) == 0 and table.dim == 64
    assert read_object_points(tmp_path / POINTS_NAME) == {}


def test_malformed_points_file_is_refused(tmp_path):
    bad = tmp_path / "object_points.npz"
    np.savez(bad, object_id=np.arange(2, dtype=np.int32), offsets=np.array([0, 5, 3]), points=np.zeros((3, 3)))
    with pytest.raises(InputError, match="offsets"):
        read_object_points(bad)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="junk.npz"):
        read_object_points(tmp_path / "junk.npz")
    with pytest.raises(InputError, match="not found"):
        read_object_points(tmp_path / "missing.npz")
    with pytest.raises(InputError):
        write_object_points(tmp_path / "x.npz", np.arange(3), [np.zeros((1, 3))])


# --- ConceptGraphs ------------------------------------------------------------------------------

def test_conceptgraphs_save_becomes_objects(tmp_path, embedder):
    path = _write_cg(tmp_path / "pcd_saves" / "full_pcd_none_overlap_post.pkl.gz",
                     [_cg_object([1, 1, 0.5], [1, 0.6, 1], "sofa", seed=1),
                      _cg_object([-2, 0, 0.4], [0.5, 0.5, 0.8], "chair", n_det=1, seed=2)])
    recs = read_conceptgraphs_map(path)
    assert recs.captions == ["sofa", "chair"] and recs.embeddings.shape == (2, 8)
    assert np.allclose(np.linalg.norm(recs.embeddings, axis=1), 1.0)
    assert list(recs.detections) == [4, 1]
    assert np.allclose(sorted(recs.boxes[0].extent), [0.6, 1, 1], atol=1e-6)
    again = read_conceptgraphs_map(path, text_embedder=embedder, min_detections=2)
    assert again.captions == ["sofa"] and again.embeddings.shape == (1, 64)
    table = read_objects_table(write_object_records(recs, tmp_path / "o.parquet", embedder="open_clip:ViT-H-14"))
    assert len(table) == 2 and len(read_object_points(tmp_path / POINTS_NAME)[0]) == 200


def test_conceptgraphs_pickle_cannot_run_code(tmp_path):
    class Evil:
        def __reduce__(self):
            return (exec, (f"open({str(tmp_path / 'pwned')!r}, 'w').write('x')",))

    path = _write_cg(tmp_path / "evil.pkl.gz", [_cg_object([0, 0, 0], [1, 1, 1], "box")], payload=Evil())
    recs = read_conceptgraphs_map(path)
    assert len(recs) == 1 and not (tmp_path / "pwned").exists()


@pytest.mark.parametrize("case, match", [
    ("not_gzip", "not a gzip"), ("no_objects", "'objects' list"), ("no_pcd", "lacks pcd_np"),
    ("bad_box", "bbox_np"), ("zero_ft", "clip_ft"), ("widths", "width"),
])
def test_malformed_conceptgraphs_saves_are_refused(tmp_path, case, match):
    path = tmp_path / f"{case}.pkl.gz"
    good = _cg_object([0, 0, 0], [1, 1, 1], "box")
    if case == "not_gzip":
        path.write_bytes(b"plain bytes")
    elif case == "no_objects":
        with gzip.open(path, "wb") as fh:
            pickle.dump({"items": []}, fh)
    else:
        obj = dict(good)
        if case == "no_pcd":
            del obj["pcd_np"]
        elif case == "bad_box":
            obj["bbox_np"] = np.zeros((4, 3))
        elif case == "zero_ft":
            obj["clip_ft"] = np.zeros(8)
        objects = [obj] if case != "widths" else [good, _cg_object([3, 0, 0], [1, 1, 1], "b", dim=4)]
        _write_cg(path, objects)
    with pytest.raises(InputError, match=match) as err:
        read_conceptgraphs_map(path)
    assert path.name in str(err.value)


# --- ScanNet -------------------------------------------------------------------------------------

def test_scannet_instances_become_objects(tmp_path, embedder):
    write_scannet_scene(tmp_path, frames=False)
    recs = read_scannet_instances(tmp_path, "scene0000_00", text_embedder=embedder)
    assert recs.captions == ["chair"]  # the floor is structure; the label maps to mpcat40
    assert list(recs.source_ids) == [1]
    # the chair box spans x 1.0-1.5, y 1.0-1.4 before the axis alignment's (+1, +2) shift
    assert recs.centroids[0][:2] == pytest.approx([2.25, 3.2], abs=1e-5)
    assert len(recs.points[0]) == 8
    table = read_objects_table(write_object_records(recs, tmp_path / "o.parquet", embedder=embedder.name))
    assert list(table.frame["caption"]) == ["chair"]


def test_scannet_without_annotations_and_malformed(tmp_path, embedder):
    write_scannet_scene(tmp_path, instances=False, frames=False)
    assert len(read_scannet_instances(tmp_path, "scene0000_00", text_embedder=embedder)) == 0
    d = write_scannet_scene(tmp_path / "b", frames=False)
    (d / "scene0000_00_vh_clean_2.0.010000.segs.json").write_text('{"segIndices": [0, 1]}')
    with pytest.raises(InputError, match="segs.json"):
        read_scannet_instances(tmp_path / "b", "scene0000_00", text_embedder=embedder)
    with pytest.raises(InputError):
        read_scannet_instances(tmp_path / "nowhere", "scene0000_00", text_embedder=embedder)


# --- box tables ----------------------------------------------------------------------------------

def test_box_tables_from_csv_and_parquet(tmp_path, embedder):
    frame = pd.DataFrame({"label": ["bed", "desk"], "cx": [1.0, 3.0], "cy": [1.0, 0.5], "cz": [0.3, 0.4],
                          "sx": [2.0, 1.2], "sy": [1.6, 0.6], "sz": [0.6, 0.8], "yaw": [0.0, 1.0],
                          "room_id": [4, 5]})
    frame.to_csv(tmp_path / "boxes.csv", index=False)
    frame.drop(columns=["yaw", "room_id"]).to_parquet(tmp_path / "boxes.parquet")
    a = read_box_table(tmp_path / "boxes.csv", text_embedder=embedder)
    b = read_box_table(tmp_path / "boxes.parquet", text_embedder=embedder)
    assert a.captions == b.captions == ["bed", "desk"] and list(a.room_ids) == [4, 5]
    assert box_iou_matrix(a.boxes, b.boxes)[0, 0] == pytest.approx(1.0)
    assert box_iou_matrix(a.boxes, b.boxes)[1, 1] < 0.9  # the yaw turned the desk
    assert a.points is None
    table = read_objects_table(write_object_records(a, tmp_path / "o.parquet", embedder=embedder.name))
    assert list(table.frame["room_id"]) == [4, 5] and not (tmp_path / POINTS_NAME).exists()
    pd.DataFrame(columns=list(frame.columns)).to_csv(tmp_path / "empty.csv", index=False)
    assert len(read_box_table(tmp_path / "empty.csv", text_embedder=embedder)) == 0


@pytest.mark.parametrize("text, match", [
    ("label,cx,cy,cz,sx,sy\nbed,0,0,0,1,1\n", "lacks column"),
    ("label,cx,cy,cz,sx,sy,sz\nbed,0,0,0,1,-1,1\n", "positive"),
    ("label,cx,cy,cz,sx,sy,sz\nbed,0,,0,1,1,1\n", "non-finite"),
    ("label,cx,cy,cz,sx,sy,sz\nbed,0,zero,0,1,1,1\n", "numbers"),
    ("label,cx,cy,cz,sx,sy,sz,room_id\nbed,0,0,0,1,1,1,1.5\n", "integers"),
    (",cx,cy,cz,sx,sy,sz\n,0,0,0,1,1,1\n", "lacks column"),
])
def test_malformed_box_tables_are_refused(tmp_path, embedder, text, match):
    path = tmp_path / "boxes.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=match) as err:
        read_box_table(path, text_embedder=embedder)
    assert "boxes.csv" in str(err.value)
