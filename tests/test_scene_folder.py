"""The scene folder format: round-trips of every record, and malformed folders."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from shapely.geometry import Polygon, box

from questmaps.errors import InputError
from questmaps.io.scene_folder import (
    fixed_list_to_numpy,
    is_scene_folder,
    read_scene,
    write_scene,
)
from questmaps.scene import Level, ObjectGT, RoomGT, Scene, TransitionGT


def _scene(seed: int = 0, *, colors: bool = True) -> Scene:
    rng = np.random.default_rng(seed)
    pts = rng.uniform([0, 0, 0], [6, 4, 5.5], (2000, 3)).astype(np.float32)
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    l_shape = Polygon([(0, 0), (3, 0), (3, 1), (1, 1), (1, 3), (0, 3)], holes=[[(0.2, 0.2), (0.5, 0.2), (0.5, 0.5)]])
    return Scene(
        scene_id=f"scene_{seed}",
        points=pts,
        colors=rng.integers(0, 256, pts.shape).astype(np.uint8) if colors else None,
        levels=[Level(0, 0.0, 2.6), Level(1, 2.85, None)],
        rooms=[
            RoomGT(0, 0, "kitchen", box(0, 0, 3, 4)),
            RoomGT(1, 0, "bedroom", box(3.1, 0, 6, 4)),
            RoomGT(2, 1, "unlabeled", l_shape),
        ],
        transitions=[
            TransitionGT(0, 0, box(3.0, 1.0, 3.1, 1.9), 0, 1, "door_open", True),
            TransitionGT(1, 0, box(3.0, 3.0, 3.1, 3.8), 0, 1, "opening", False),
        ],
        objects=[
            ObjectGT(0, 0, 0, "table", np.array([1.0, 2.0, 0.4]), rot, np.array([0.6, 0.4, 0.4])),
            ObjectGT(1, 2, 1, "bed", np.array([0.5, 2.0, 3.1]), np.eye(3), np.array([1.0, 0.8, 0.25])),
        ],
        meta={"seed": seed, "style": {"name": "test"}, "list": [1, 2]},
    )


def test_round_trip(tmp_path):
    s = _scene()
    path = write_scene(s, tmp_path / "s")
    assert is_scene_folder(path) and not is_scene_folder(tmp_path)
    back = read_scene(path)
    assert back.scene_id == s.scene_id and back.meta == s.meta
    np.testing.assert_array_equal(back.points, s.points)
    np.testing.assert_array_equal(back.colors, s.colors)
    assert back.levels == s.levels
    assert [(r.room_id, r.level, r.label) for r in back.rooms] == [(r.room_id, r.level, r.label) for r in s.rooms]
    for a, b in zip(back.rooms, s.rooms):
        assert a.polygon.equals(b.polygon) and len(a.polygon.interiors) == len(b.polygon.interiors)
    for a, b in zip(back.transitions, s.transitions):
        assert (a.transition_id, a.level, a.room_a, a.room_b, a.kind, a.has_lintel) == (
            b.transition_id, b.level, b.room_a, b.room_b, b.kind, b.has_lintel)
        assert a.polygon.equals(b.polygon)
    for a, b in zip(back.objects, s.objects):
        assert (a.object_id, a.room_id, a.level, a.category) == (b.object_id, b.room_id, b.level, b.category)
        np.testing.assert_allclose(a.center, b.center)
        np.testing.assert_allclose(a.rotation, b.rotation)
        np.testing.assert_allclose(a.half_extents, b.half_extents)
    rooms = pq.read_table(path / "rooms.parquet")
    assert rooms.schema.field("area_m2").type == pa.float32()
    assert rooms.column("area_m2").to_pylist()[0] == pytest.approx(12.0)


def test_bare_scan_and_no_points(tmp_path):
    s = Scene("bare", np.zeros((5, 3), np.float32))
    path = write_scene(s, tmp_path / "bare")
    back = read_scene(path)
    assert back.colors is None and back.rooms == [] and back.transitions == [] and back.objects == []
    assert back.levels == []
    for name in ("rooms.parquet", "transitions.parquet", "objects.parquet"):
        (path / name).unlink()  # the GT tables are optional
    assert read_scene(path).rooms == []
    lazy = read_scene(write_scene(_scene(), tmp_path / "lazy"), load_points=False)
    assert lazy.points.shape == (0, 3) and len(lazy.rooms) == 3


def test_rewrite_replaces_whole_folder(tmp_path):
    path = write_scene(_scene(0), tmp_path / "s")
    (path / "stale.txt").write_text("old")
    write_scene(_scene(1, colors=False), path)
    back = read_scene(path)
    assert back.meta["seed"] == 1 and back.colors is None
    assert not (path / "stale.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"], "no temporary folders left"


def test_fixed_list_empty():
    assert fixed_list_to_numpy(pa.array([], pa.list_(pa.float32(), 3)), 3).shape == (0, 3)


@pytest.fixture
def folder(tmp_path):
    return write_scene(_scene(), tmp_path / "base")


def _mutated(folder, tmp_path, name, mutate):
    p = tmp_path / name
    shutil.copytree(folder, p)
    mutate(p)
    return p


def _edit_json(p, **changes):
    doc = json.loads((p / "scene.json").read_text())
    doc.update(changes)
    for k, v in list(doc.items()):
        if v is None and k in changes:
            del doc[k]
    (p / "scene.json").write_text(json.dumps(doc))


MALFORMED = {
    "no_scene_json": (lambda p: (p / "scene.json").unlink(), "scene.json", "not a scene folder"),
    "bad_json": (lambda p: (p / "scene.json").write_text("{oops"), "scene.json", "invalid JSON"),
    "json_list": (lambda p: (p / "scene.json").write_text("[]"), "scene.json", "JSON object"),
    "future_schema": (lambda p: _edit_json(p, schema_version="2.0"), "scene.json", "not supported"),
    "no_scene_id": (lambda p: _edit_json(p, scene_id=None), "scene.json", "scene_id"),
    "bad_level": (lambda p: _edit_json(p, levels=[{"index": 0}]), "scene.json", "levels"),
    "no_points": (lambda p: (p / "points.npz").unlink(), "base", "missing points.npz"),
    "points_garbage": (lambda p: (p / "points.npz").write_bytes(b"garbage"), "points.npz", "unreadable"),
    "points_no_key": (lambda p: np.savez(p / "points.npz", xyz=np.zeros((3, 3))), "points.npz", "unreadable"),
    "points_2d": (lambda p: np.savez(p / "points.npz", points=np.zeros((3, 2))), "points.npz", "(N, 3)"),
    "colors_mismatch": (
        lambda p: np.savez(p / "points.npz", points=np.zeros((3, 3)), colors=np.zeros((2, 3), np.uint8)),
        "points.npz", "do not match",
    ),
    "rooms_garbage": (lambda p: (p / "rooms.parquet").write_bytes(b"garbage"), "rooms.parquet", "unreadable"),
    "rooms_columns": (
        lambda p: pq.write_table(pa.table({"room_id": [1]}), p / "rooms.parquet"), "rooms.parquet", "missing columns",
    ),
    "bad_wkt": (
        lambda p: pq.write_table(
            pq.read_table(p / "rooms.parquet").set_column(
                3, "polygon_wkt", pa.array(["POLYGON ((0 0, 1"] * 3)), p / "rooms.parquet"),
        "rooms.parquet", "WKT",
    ),
    "not_polygon": (
        lambda p: pq.write_table(
            pq.read_table(p / "transitions.parquet").set_column(
                2, "polygon_wkt", pa.array(["LINESTRING (0 0, 1 1)"] * 2)), p / "transitions.parquet"),
        "transitions.parquet", "POLYGON",
    ),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_folder(folder, tmp_path, case):
    mutate, names, words = MALFORMED[case]
    p = _mutated(folder, tmp_path, case, mutate)
    with pytest.raises(InputError) as info:
        read_scene(p)
    msg = str(info.value)
    assert words in msg and "\n" not in msg
    assert str(p) in msg and (names in msg or names == "base")
