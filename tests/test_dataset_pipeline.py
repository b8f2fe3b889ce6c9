"""Imported scenes run through the same map and evaluation commands as generated scenes."""

from __future__ import annotations

import json

import pytest

from questmaps.config import load_config
from questmaps.datasets.importer import import_dataset
from questmaps.pipeline.map_scene import map_scene
from questmaps.segment.build import build_segmenter
from questmaps.segment.evaluate import evaluate_segmenter
from tests.dataset_fixtures import write_mp3d_scan, write_s3d_scene


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    t = tmp_path_factory.mktemp("datasets")
    write_mp3d_scan(t / "mp", frames=False)
    write_s3d_scene(t / "s3d", perspective=False)
    import_dataset("matterport3d", t / "mp", t / "mp_out", density=200, progress=False)
    import_dataset("structured3d", t / "s3d", t / "s3d_out", progress=False)
    return t


def test_map_imported_matterport_house(imported):
    s = map_scene(imported / "mp_out" / "mpA", out=imported / "bundle_mp", segmenter="gt", progress=False,
                  pictures=False)
    assert (s.levels, s.rooms, s.transitions) == (2, 5, 3)
    assert 1 <= s.objects <= 3 and s.labeled_rooms >= 1  # the tagger may miss an object


def test_map_and_evaluate_imported_structured3d(imported):
    s = map_scene(imported / "s3d_out" / "scene_03300", out=imported / "bundle_s3d", segmenter="geometric",
                  progress=False, pictures=False)
    assert s.levels == 1 and s.rooms >= 1
    cfg = load_config()
    metrics = evaluate_segmenter(scenes_dir=imported / "mp_out", out_metrics=imported / "m.json", split="train",
                                 segmenter=build_segmenter(cfg, name="geometric"))
    saved = json.loads((imported / "m.json").read_text())
    assert saved["room_gt"] == metrics["room_gt"]
    assert saved["n_levels"] == 2 and (saved["room_gt"], saved["transition_gt"]) == (5, 3)
    assert saved["room_pred"] >= 1 and not saved["failures"]
