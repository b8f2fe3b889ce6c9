"""The versioned map bundle: round trip, schema checks, atomic writes."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from map_fakes import WordEmbedder, corridor_bundle
from shapely.geometry import box

from questmaps.errors import BundleError
from questmaps.raster.grid import rasterize
from questmaps.topomap.bundle import BUNDLE_SCHEMA_VERSION, read_bundle, write_bundle
from questmaps.topomap.records import MapTransition, empty_objects


def _with_extras(b):
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(0, 12, (500, 2)), rng.uniform(0, 2.6, 500)].astype(np.float32)
    b.rasters = [rasterize(pts, floor_z=0.0, ceiling_z=2.6)]
    b.points, b.point_rooms = pts, rng.integers(-1, 4, 500).astype(np.int32)
    b.rooms[3].embedding = None  # a room without objects
    b.rooms[3].label_score = float("nan")
    b.transitions.append(MapTransition(9, 0, box(11, 0, 11.2, 1), 3, None, 0.4))  # to the outside
    return b


def test_round_trip(tmp_path):
    b = _with_extras(corridor_bundle(4))
    write_bundle(b, tmp_path / "b")
    r = read_bundle(tmp_path / "b")
    assert [x.room_id for x in r.rooms] == [0, 1, 2, 3]
    assert [x.label for x in r.rooms] == [x.label for x in b.rooms]
    np.testing.assert_allclose(r.rooms[1].embedding, b.rooms[1].embedding)
    assert r.rooms[3].embedding is None and np.isnan(r.rooms[3].label_score)
    assert r.rooms[0].polygon.equals(b.rooms[0].polygon)
    assert r.transitions[-1].room_b is None and r.transitions[0].room_a == 0
    assert r.objects.frame["room_id"].tolist() == b.objects.frame["room_id"].tolist()
    np.testing.assert_allclose(r.objects.embeddings, b.objects.embeddings)
    assert r.embedder == "fake-words" and r.embedding_dim == 64
    np.testing.assert_array_equal(r.point_rooms, b.point_rooms)
    assert r.rasters[0].grid == b.rasters[0].grid
    doc = json.loads((tmp_path / "b" / "bundle.json").read_text())
    assert (
        doc["schema_version"] == BUNDLE_SCHEMA_VERSION
        and doc["counts"]["rooms_with_embedding"] == 3
    )
    gj = json.loads((tmp_path / "b" / "rooms.geojson").read_text())
    kinds = [f["properties"]["feature_type"] for f in gj["features"]]
    assert kinds.count("room") == 4 and kinds.count("transition") == 4
    graph = json.loads((tmp_path / "b" / "graph.json").read_text())
    assert {"nodes", "edges"} <= set(graph)
    schema = pq.read_schema(tmp_path / "b" / "rooms.parquet")
    assert str(schema.field("embedding").type) == "fixed_size_list<element: float>[64]"


def test_bundle_without_embedder(tmp_path):
    b = corridor_bundle(2)
    for r in b.rooms:
        r.embedding, r.label = None, "unlabeled"
    b.objects, b.embedder, b.embedding_dim = empty_objects(), "", 0
    write_bundle(b, tmp_path / "b")
    r = read_bundle(tmp_path / "b")
    assert (
        r.embedding_dim == 0 and all(x.embedding is None for x in r.rooms) and len(r.objects) == 0
    )


def test_missing_and_foreign_bundles(tmp_path):
    with pytest.raises(BundleError, match="no map bundle"):
        read_bundle(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BundleError, match="no bundle.json"):
        read_bundle(tmp_path / "empty")
    write_bundle(corridor_bundle(2), tmp_path / "b")
    meta = tmp_path / "b" / "bundle.json"
    doc = json.loads(meta.read_text())
    meta.write_text(json.dumps({**doc, "schema_version": "1.7"}))
    assert len(read_bundle(tmp_path / "b").rooms) == 2  # a newer minor version still reads
    meta.write_text(json.dumps({**doc, "schema_version": "2.0"}))
    with pytest.raises(BundleError, match="'2.0' is not supported"):
        read_bundle(tmp_path / "b")
    meta.write_text("{not json")
    with pytest.raises(BundleError, match="invalid JSON"):
        read_bundle(tmp_path / "b")


def test_malformed_tables(tmp_path):
    write_bundle(corridor_bundle(2), tmp_path / "b")
    (tmp_path / "b" / "transitions.parquet").write_bytes(b"garbage")
    with pytest.raises(BundleError, match="transitions.parquet.*not a readable Parquet"):
        read_bundle(tmp_path / "b")
    write_bundle(corridor_bundle(2), tmp_path / "c")
    (tmp_path / "c" / "rooms.parquet").unlink()
    with pytest.raises(BundleError, match="rooms.parquet: missing"):
        read_bundle(tmp_path / "c")
    write_bundle(corridor_bundle(2), tmp_path / "d")
    doc = json.loads((tmp_path / "d" / "bundle.json").read_text())
    doc["embedder"]["dim"] = 32
    (tmp_path / "d" / "bundle.json").write_text(json.dumps(doc))
    with pytest.raises(BundleError, match="dimension 32"):
        read_bundle(tmp_path / "d")


def test_write_is_atomic(tmp_path):
    write_bundle(corridor_bundle(2), tmp_path / "b")

    def broken(bundle, folder):
        raise RuntimeError("picture failed")

    with pytest.raises(RuntimeError):
        write_bundle(corridor_bundle(3, embedder=WordEmbedder()), tmp_path / "b", figures=broken)
    assert len(read_bundle(tmp_path / "b").rooms) == 2  # the old bundle is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]  # no temporary folders left
