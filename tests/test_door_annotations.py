"""Door annotation files: derived from portals, hand edits kept, validation, a DVC round trip."""

from __future__ import annotations

import json
import os
import re
import subprocess

import pytest

from questmaps.datasets.door_annotations import (
    annotation_path,
    derive_annotations,
    derive_file,
    read_annotations,
    update_annotations,
    validate_annotations,
    validate_files,
    write_annotations,
)
from questmaps.datasets.matterport3d import read_house
from questmaps.errors import InputError
from tests.dataset_fixtures import write_mp3d_scan


@pytest.fixture
def house(tmp_path):
    d = write_mp3d_scan(tmp_path / "mp", frames=False)
    return read_house(d / "house_segmentations" / "mpA.house")


def test_derived_from_portals(house, tmp_path):
    doc = derive_annotations(house)
    assert doc["type"] == "FeatureCollection" and doc["version"] == "1.0" and doc["scan"] == "mpA"
    feats = {f["id"]: f["properties"] for f in doc["features"]}
    assert set(feats) == {"portal-0", "portal-1", "portal-2"}
    assert feats["portal-0"]["regions"] == [0, 1] and feats["portal-0"]["level"] == 0
    assert feats["portal-2"]["kind"] == "stairs" and feats["portal-2"]["origin"] == "portal"
    path = write_annotations(doc, tmp_path / "a.geojson")
    assert validate_annotations(path, house=house) == []
    assert read_annotations(path) == json.loads(json.dumps(doc))


def test_hand_edits_survive_rederiving(house, tmp_path):
    path = annotation_path(tmp_path / "ann", "mpA")
    doc = update_annotations(house, path)
    assert doc["revision"] == 1
    doc["features"][0]["geometry"]["coordinates"] = [[[3.9, 2.1], [4.3, 2.1], [4.3, 2.9], [3.9, 2.9], [3.9, 2.1]]]
    doc["features"][1]["properties"]["status"] = "deleted"
    del doc["features"][2]  # dropped by hand: comes back on the next update (mark it deleted instead)
    doc["features"].append({"type": "Feature", "id": "hand-1", "geometry": doc["features"][0]["geometry"],
                            "properties": {"level": 1, "regions": [2, 4], "kind": "opening", "origin": "hand",
                                           "portal": None, "has_lintel": True, "status": "ok"}})
    write_annotations(doc, path)
    again = update_annotations(house, path)
    by_id = {f["id"]: f for f in again["features"]}
    assert set(by_id) == {"portal-0", "portal-1", "portal-2", "hand-1"} and again["revision"] == 2
    assert by_id["portal-0"]["geometry"]["coordinates"][0][0] == [3.9, 2.1]
    assert by_id["portal-1"]["properties"]["status"] == "deleted"
    assert update_annotations(house, path)["revision"] == 2  # nothing new: no new revision


def _doc_with(house, edit):
    doc = derive_annotations(house)
    edit(doc)
    return doc


@pytest.mark.parametrize("edit,match", [
    (lambda d: d.update(version="2.0"), "version '2.0' is not supported"),
    (lambda d: d.update(type="Feature"), "not a GeoJSON FeatureCollection"),
    (lambda d: d["features"][0]["properties"].update(regions=[1, 1]), r"feature 0 \(portal-0\): joins region 1 to itself"),
    (lambda d: d["features"][0]["properties"].update(regions=[0]), "regions must be a list of two"),
    (lambda d: d["features"][1]["properties"].update(regions=[2, 17]), r"region\(s\) \[17\] are not regions"),
    (lambda d: d["features"][0]["properties"].update(kind="window"), "kind must be one of"),
    (lambda d: d["features"][0]["properties"].update(level="0"), "level must be an integer"),
    (lambda d: d["features"][1].update(id="portal-0"), "same id as feature 0"),
    (lambda d: d["features"][0].update(geometry={"type": "Point", "coordinates": [1, 2]}), "must be a Polygon"),
    (lambda d: d["features"][0].update(geometry={"type": "Polygon", "coordinates": [[[0, 0], [1, 1], [1, 0], [0, 1], [0, 0]]]}),
     "invalid polygon"),
    (lambda d: d["features"][0].update(geometry={"type": "Polygon", "coordinates": [[[0, 0], [4100, 0], [4100, 50], [0, 0]]]}),
     "wrong units"),
    (lambda d: d["features"][0].update(geometry={"type": "Polygon", "coordinates": "x"}), "unreadable geometry"),
])
def test_validation_problems(house, tmp_path, edit, match):
    path = tmp_path / "mpA.geojson"
    path.write_text(json.dumps(_doc_with(house, edit)))
    problems = validate_annotations(path, house=house)
    assert any(re.search(match, p) for p in problems), problems
    assert all(p.startswith(f"{path}: ") for p in problems)
    if "not regions" not in match:  # region existence is checked only against a house
        with pytest.raises(InputError, match="mpA.geojson"):
            read_annotations(path)


def test_unreadable_and_empty_files(tmp_path):
    bad = tmp_path / "bad.geojson"
    bad.write_text('{"type": "FeatureCollection",\n "features": [}')
    assert validate_annotations(bad) == [f"{bad}: invalid JSON (Expecting value at line 2)"]
    assert validate_annotations(tmp_path / "none.geojson") == [f"{tmp_path / 'none.geojson'}: annotation file not found"]
    empty = tmp_path / "empty.geojson"
    empty.write_text(json.dumps({"type": "FeatureCollection", "schema": "questmaps.door_annotations",
                                 "version": "1.0", "scan": "x", "revision": 1, "features": []}))
    assert validate_annotations(empty) == [] and read_annotations(empty)["features"] == []


def test_dvc_push_pull_round_trip(house, tmp_path, monkeypatch):
    """``dvc add data/annotations`` + a local remote: a second clone pulls the same files."""
    monkeypatch.setenv("DVC_NO_ANALYTICS", "1")
    monkeypatch.setenv("DVC_SITE_CACHE_DIR", str(tmp_path / "site"))
    from dvc.repo import Repo

    git = ["git", "-c", "user.name=test", "-c", "user.email=test@example.org"]
    a = tmp_path / "a"
    subprocess.run(["git", "init", "-q", str(a)], check=True)
    repo = Repo.init(str(a))
    update_annotations(house, annotation_path(a / "data" / "annotations" / "matterport3d", "mpA"))
    repo.add(str(a / "data" / "annotations"))
    with repo.config.edit() as cfg:
        cfg["remote"]["local"] = {"url": os.path.relpath(tmp_path / "remote", a / ".dvc")}
        cfg["core"]["remote"] = "local"
    repo.push()
    subprocess.run(git + ["-C", str(a), "add", "-A"], check=True)
    subprocess.run(git + ["-C", str(a), "commit", "-qm", "annotations"], check=True)
    subprocess.run(["git", "clone", "-q", str(a), str(tmp_path / "b")], check=True)
    b = Repo(str(tmp_path / "b"))
    b.pull()
    got = tmp_path / "b" / "data" / "annotations" / "matterport3d" / "mpA.geojson"
    assert got.read_text() == (a / "data" / "annotations" / "matterport3d" / "mpA.geojson").read_text()
    assert b.status() == {} and repo.status() == {}
    assert validate_annotations(got, house=house) == []


def test_derive_and_validate_files(tmp_path):
    d = write_mp3d_scan(tmp_path / "mp", frames=False)
    path = derive_file(d / "house_segmentations" / "mpA.house", tmp_path / "ann")
    assert path.name == "mpA.geojson"
    assert validate_files([path], mp3d_root=tmp_path / "mp") == []
    other = tmp_path / "ann" / "nope.geojson"
    other.write_text(path.read_text())
    problems = validate_files([path, other], mp3d_root=tmp_path / "mp")
    assert len(problems) == 1 and "nope.house: .house file not found" in problems[0]
