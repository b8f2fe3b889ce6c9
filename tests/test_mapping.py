"""The per-scene pipeline: build_map (in memory, with stand-in models) and map_scene (files, real
sentence encoder with the training-free averaged labeler)."""

import json
from dataclasses import replace

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from map_fakes import MeanLabeler, WordEmbedder, objects_table
from shapely.geometry import box
from synth_fixtures import two_room_scene

from questmaps.errors import CheckpointError, InputError
from questmaps.io.pointcloud import write_points
from questmaps.io.scene_folder import write_scene
from questmaps.pipeline.map_scene import build_map, map_scene, renumber
from questmaps.raster.grid import rasterize
from questmaps.segment.gt import GTSegmenter
from questmaps.segment.types import RoomInstance, Segmentation, TransitionInstance
from questmaps.topomap.query import TopoMap


@pytest.fixture(scope="module")
def scene():
    return two_room_scene(points_target=40_000)


@pytest.fixture(scope="module")
def raster(scene):
    lv = scene.levels[0]
    return rasterize(scene.points, floor_z=lv.floor_z, ceiling_z=lv.ceiling_z)


def _gt(scene):
    return GTSegmenter(rooms=scene.rooms, transitions=scene.transitions)


def test_build_map_assigns_and_labels(scene, raster):
    e = WordEmbedder()
    # a stove in room 1, a pillow in room 0, and a fridge in the doorway strip (x 4.0-4.15),
    # nearer room 1's cells
    objs = objects_table(
        [(1.0, 1.0, 0.4), (6.0, 2.0, 0.5), (4.12, 1.5, 0.9)], ["pillow", "stove", "fridge"], e
    )
    b = build_map(
        scene, rasters=[raster], segmenter=_gt(scene), labeler=MeanLabeler(e), objects=objs
    )
    assert [r.room_id for r in b.rooms] == [0, 1]
    assert b.objects.frame["room_id"].tolist() == [0, 1, 1]
    assert [r.label for r in b.rooms] == ["bedroom", "kitchen"]
    assert [r.num_objects for r in b.rooms] == [1, 2]
    assert (b.transitions[0].room_a, b.transitions[0].room_b) == (0, 1)
    assert b.embedder == "fake-words" and b.embedding_dim == e.dim
    # the stored cloud: each point's room matches the GT box it lies in
    inside0 = (
        (b.points[:, 0] > 0.2)
        & (b.points[:, 0] < 3.8)
        & (b.points[:, 1] > 0.2)
        & (b.points[:, 1] < 3.1)
    )
    assert (b.point_rooms[inside0] == 0).all() and inside0.sum() > 1000


def test_room_without_objects_is_labeled_by_area_but_not_queryable(scene, raster):
    e = WordEmbedder()
    objs = objects_table([(1.0, 1.0, 0.4)], ["pillow"], e)
    b = build_map(
        scene, rasters=[raster], segmenter=_gt(scene), labeler=MeanLabeler(e), objects=objs
    )
    assert b.rooms[1].num_objects == 0 and b.rooms[1].embedding is None
    assert b.rooms[1].label == "hallway"  # what the stand-in labeler says for an empty room
    assert TopoMap(b, embedder=e).query("stove")[0].room_id == 0  # only room 0 is ranked


def test_no_objects_gives_rooms_only(scene, raster):
    b = build_map(scene, rasters=[raster], segmenter=_gt(scene), labeler=None, objects=None)
    assert len(b.rooms) == 2 and all(
        r.label == "unlabeled" and r.embedding is None for r in b.rooms
    )
    assert b.embedder == "" and b.embedding_dim == 0
    assert any("need objects" in n for n in b.meta["notes"])


def test_renumber_makes_ids_unique_across_levels(raster):
    g = raster.grid
    m = np.zeros(g.shape, bool)
    seg = Segmentation(
        grid=g,
        level=0,
        rooms=[
            RoomInstance(0, 0, m, box(0, 0, 1, 1), 0.9),
            RoomInstance(1, 0, m, box(1, 0, 2, 1), 0.9),
        ],
        transitions=[TransitionInstance(0, 0, m, box(1, 0, 1.1, 1), 0.8, 0, 1)],
    )
    out = renumber([seg, replace(seg, level=1)])
    assert [r.room_id for s in out for r in s.rooms] == [0, 1, 2, 3]
    assert [(t.transition_id, t.room_a, t.room_b) for s in out for t in s.transitions] == [
        (0, 0, 1),
        (1, 2, 3),
    ]


def test_map_scene_end_to_end(tmp_path, scene):
    folder = write_scene(scene, tmp_path / "scene")
    objs = tmp_path / "objects.parquet"
    cents = np.array([[1, 1, 0.5], [2, 2, 0.5], [5, 1, 0.9], [6, 2, 0.9]], np.float32)
    pq.write_table(
        pa.table(
            {
                "centroid": pa.FixedSizeListArray.from_arrays(pa.array(cents.reshape(-1)), 3),
                "caption": ["double bed", "pillow", "stove", "refrigerator"],
            }
        ),
        objs,
    )
    s = map_scene(folder, out=tmp_path / "bundle", segmenter="gt", objects=objs, progress=False)
    assert (s.rooms, s.transitions, s.objects, s.queryable_rooms) == (2, 1, 4, 2)
    assert {"load", "raster", "models", "segment", "label", "write"} <= set(s.timings_s)
    from questmaps.config import load_config
    from questmaps.label.build import default_labeler_checkpoint

    # the shipped labeler by default; without it the untrained baseline, and the summary says which
    shipped = default_labeler_checkpoint(load_config()).is_file()
    assert ("contrastive" if shipped else "averaged") in s.labeler
    names = {p.name for p in (tmp_path / "bundle").iterdir()}
    assert {
        "bundle.json",
        "rooms.parquet",
        "graph.json",
        "overview.png",
        "rooms.ply",
        "raster",
    } <= names
    doc = json.loads((tmp_path / "bundle" / "bundle.json").read_text())
    assert doc["embedder"]["name"] == "minilm-l6-v2" and "/" not in doc["source"]
    tm = TopoMap.load(tmp_path / "bundle")
    assert tm.query("somewhere to sleep", top_k=1)[0].room_id == 0
    assert tm.query("a place to cook", top_k=1)[0].room_id == 1


def test_map_scene_point_cloud_without_objects(tmp_path, scene):
    cloud = write_points(tmp_path / "scan.ply", scene.points, scene.colors)
    s = map_scene(cloud, out=tmp_path / "bundle", segmenter="geometric", progress=False)
    assert s.rooms >= 2 and s.transitions >= 1 and s.objects == 0 and s.labeler.startswith("none")
    assert any("need objects" in n for n in s.notes)
    graph = json.loads((tmp_path / "bundle" / "graph.json").read_text())
    assert sum(e.get("relation") == "transition" for e in graph["edges"]) >= 1


def test_map_scene_bad_inputs(tmp_path, scene):
    with pytest.raises(InputError, match="input not found"):
        map_scene(tmp_path / "missing.ply", out=tmp_path / "b", progress=False)
    (tmp_path / "plain").mkdir()
    with pytest.raises(InputError, match="not a scene folder"):
        map_scene(tmp_path / "plain", out=tmp_path / "b", progress=False)
    folder = write_scene(replace(scene, objects=[]), tmp_path / "scene")
    with pytest.raises(CheckpointError, match="nope.pt: segmenter checkpoint not found"):
        map_scene(
            folder,
            out=tmp_path / "b",
            segmenter="maskrcnn",
            checkpoint=tmp_path / "nope.pt",
            progress=False,
        )
    with pytest.raises(CheckpointError, match="labeler checkpoint not found"):
        map_scene(
            folder,
            out=tmp_path / "b",
            segmenter="gt",
            labeler_checkpoint=tmp_path / "x.pt",
            progress=False,
        )
    with pytest.raises(InputError, match="unknown segmenter"):
        map_scene(folder, out=tmp_path / "b", segmenter="magic", progress=False)
    bad = tmp_path / "objects.parquet"
    pq.write_table(pa.table({"caption": ["bed"]}), bad)
    with pytest.raises(InputError, match="lacks column.*centroid"):
        map_scene(folder, out=tmp_path / "b", segmenter="gt", objects=bad, progress=False)
    cloud = write_points(tmp_path / "scan.npz", scene.points)
    with pytest.raises(InputError, match="needs a scene folder with ground-truth rooms"):
        map_scene(cloud, out=tmp_path / "b", segmenter="gt", progress=False)
    assert not (tmp_path / "b").exists()  # nothing half-written


def test_renumber_keeps_ids_that_are_already_unique(raster):
    g = raster.grid
    m = np.zeros(g.shape, bool)
    low = Segmentation(
        grid=g,
        level=0,
        rooms=[RoomInstance(3, 0, m, box(0, 0, 1, 1), 1.0)],
        transitions=[TransitionInstance(5, 0, m, box(0, 0, 0.5, 0.5), 1.0, 3, 8)],
    )  # stairs
    high = Segmentation(grid=g, level=1, rooms=[RoomInstance(8, 1, m, box(0, 0, 1, 1), 1.0)])
    out = renumber([low, high])
    assert [r.room_id for s in out for r in s.rooms] == [3, 8]
    assert (out[0].transitions[0].room_a, out[0].transitions[0].room_b) == (3, 8)


def test_a_scene_folder_with_frames_gets_its_objects_from_them(tmp_path):
    """``questmaps map`` on a scene folder with posed RGB-D frames fuses its objects from them
    (not from ground truth), so a scan with frames gets labels and answers queries."""
    from synth_fixtures import two_room_house

    from questmaps.synth.render import render_scene_frames
    from questmaps.topomap import read_bundle_meta

    folder = write_scene(two_room_scene(points_target=40_000), tmp_path / "scene")
    render_scene_frames(two_room_house(), folder, width=160, height=120, frames_per_room=16,
                        views_per_object=0, progress=False, threads=1)
    s = map_scene(folder, out=tmp_path / "bundle", segmenter="gt", progress=False, pictures=False)
    meta = read_bundle_meta(tmp_path / "bundle")
    assert meta["objects_source"] == "3D object map from the posed RGB-D frames"
    assert any("fused from 32 posed RGB-D frames" in n for n in s.notes)
    assert s.objects >= 1 and s.queryable_rooms >= 1
