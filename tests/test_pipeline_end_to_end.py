"""The complete pipeline scored end to end (labelled room mAP@0.5), the object_map stage (kill and
resume), and labeler rooms built from fused object maps."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from questmaps.config import default_config
from questmaps.label.labeler import LabelResult
from questmaps.label.room_types import ROOM_LABELS
from questmaps.metrics.end_to_end import LabelledLevel, labelled_map50, results_table

ROOT = Path(__file__).resolve().parent.parent


def _square(shape, r0, r1, c0, c1):
    m = np.zeros(shape, bool)
    m[r0:r1, c0:c1] = True
    return m


def test_labelled_map_needs_the_mask_and_the_label():
    shape = (20, 20)
    a, b = _square(shape, 0, 10, 0, 10), _square(shape, 10, 20, 10, 20)
    gt = dict(shape=shape, gt_masks=[a, b], gt_labels=["kitchen", "bedroom"])
    right = labelled_map50([LabelledLevel(**gt, pred_masks=[a, b], pred_labels=["kitchen", "bedroom"],
                                          pred_scores=[0.9, 0.8])])
    assert right["map50"] == pytest.approx(1.0) and right["n_classes"] == 2
    swapped = labelled_map50([LabelledLevel(**gt, pred_masks=[a, b], pred_labels=["bedroom", "kitchen"],
                                            pred_scores=[0.9, 0.8])])
    assert swapped["map50"] == pytest.approx(0.0)
    shifted = _square(shape, 0, 10, 6, 16)  # IoU 4/16 with a: a right label does not save a wrong room
    wrong_room = labelled_map50([LabelledLevel(**gt, pred_masks=[shifted, b], pred_labels=["kitchen", "bedroom"],
                                               pred_scores=[0.9, 0.8])])
    assert wrong_room["per_class"] == {"kitchen": 0.0, "bedroom": 1.0}


def test_unlabeled_ground_truth_is_not_scored():
    shape = (20, 20)
    a, b = _square(shape, 0, 10, 0, 10), _square(shape, 10, 20, 10, 20)
    lv = LabelledLevel(shape=shape, gt_masks=[a, b], gt_labels=["kitchen", "unlabeled"], pred_masks=[a, b],
                       pred_labels=["kitchen", "office"], pred_scores=[0.9, 0.95])
    res = labelled_map50([lv])
    assert res["map50"] == pytest.approx(1.0) and res["n_gt"] == 1 and res["n_pred"] == 1


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    from questmaps.synth.generate import generate_dataset

    out = tmp_path_factory.mktemp("e2e")
    generate_dataset(out, n_scenes=2, seed=21, min_rooms=3, max_rooms=4, heldout_styles=(),
                     difficulty={"points_target": 15_000}, threads=1, progress=False)
    return out


class _Oracle:
    """A labeler that reads each room's true label off the GT room under it (or a fixed wrong one)."""

    def __init__(self, truth: dict[str, str], *, wrong: bool = False):
        self.truth, self.wrong = truth, wrong

    def predict_rooms(self, rooms):
        labels = [("bathroom" if self.truth.get(r.key) != "bathroom" else "kitchen") if self.wrong
                  else self.truth.get(r.key, "unknown") for r in rooms]
        n = len(rooms)
        return LabelResult(labels=labels, scores=np.ones(n, np.float32), embeddings=np.zeros((n, 0), np.float32),
                           probs=np.zeros((n, len(ROOM_LABELS)), np.float32), notes=[""] * n)


def test_end_to_end_scores_each_segmenter_labeler_and_object_source(tiny_dataset):
    from questmaps.embed import build_text_embedder
    from questmaps.io.scene_folder import read_scene
    from questmaps.pipeline.evaluate import ObjectSource, evaluate_end_to_end

    truth = {}
    for d in sorted(p for p in tiny_dataset.iterdir() if (p / "scene.json").is_file()):
        s = read_scene(d, load_points=False)
        truth |= {f"{s.scene_id}/{r.room_id}": r.label for r in s.rooms}
    emb = build_text_embedder("minilm")
    doc = evaluate_end_to_end(
        tiny_dataset, config=default_config(), segmenters=["gt", "geometric"],
        labelers={"oracle": _Oracle(truth), "wrong": _Oracle(truth, wrong=True)}, embedder=emb,
        sources={"gt": ObjectSource("gt")}, split=None, progress=False)
    rows = {(r["segmenter"], r["labeler"]): r for r in doc["results"]}
    assert set(rows) == {("gt", "oracle"), ("gt", "wrong"), ("geometric", "oracle"), ("geometric", "wrong")}
    assert doc["n_scenes"] == 2 and doc["n_levels"] >= 2
    # ground-truth rooms keep their ids, so the oracle labels them all right: mAP 1; wrong labels: 0
    assert rows[("gt", "oracle")]["map50"] == pytest.approx(1.0)
    assert rows[("gt", "wrong")]["map50"] == pytest.approx(0.0)
    geo = rows[("geometric", "oracle")]
    assert geo["n_gt"] == rows[("gt", "oracle")]["n_gt"] and 0.0 <= (geo["map50"] or 0.0) <= 1.0
    assert "| gt |" in results_table(doc)


def test_fused_objects_missing_is_a_clear_error(tiny_dataset, tmp_path):
    from questmaps.errors import InputError
    from questmaps.io.scene_folder import read_scene
    from questmaps.pipeline.evaluate import ObjectSource

    scene = read_scene(next(p for p in tiny_dataset.iterdir() if (p / "scene.json").is_file()), load_points=False)
    with pytest.raises(InputError, match="object_map stage"):
        ObjectSource("fused", tmp_path).table(scene, embedder=None, seed=0)


def test_rooms_from_an_object_map_use_the_gt_rooms(tmp_path):
    from shapely.geometry import box

    from questmaps.embed import build_text_embedder
    from questmaps.label.data import rooms_from_object_map
    from questmaps.objects.table import write_objects_table
    from questmaps.scene import Level, RoomGT, Scene

    emb = build_text_embedder("minilm")
    scene = Scene("s", np.zeros((0, 3), np.float32), levels=[Level(0, 0.0, 2.6)],
                  rooms=[RoomGT(0, 0, "kitchen", box(0, 0, 4, 4)), RoomGT(1, 0, "bedroom", box(5, 0, 9, 4))])
    captions = ["oven", "bed", "lamp"]
    cents = np.array([[1, 1, 0.5], [7, 2, 0.4], [4.4, 1, 1.0]], np.float32)  # the lamp sits in the wall gap
    path = write_objects_table(tmp_path / "objects.parquet", object_ids=[0, 1, 2], room_ids=[-1, -1, -1],
                               levels=[0, 0, 0], centroids=cents, captions=captions,
                               embeddings=emb.encode(captions), embedder=emb.name)
    rooms = rooms_from_object_map(scene, path, embedder=emb)
    assert [r.label for r in rooms] == ["kitchen", "bedroom"]
    assert rooms[0].captions == ("oven", "lamp") and rooms[1].captions == ("bed",)  # lamp: nearest room
    assert rooms[0].area_m2 == pytest.approx(16.0)


def _tiny_params(tmp_path: Path) -> Path:
    doc = yaml.safe_load((ROOT / "params.yaml").read_text())
    doc["frames"].update({"width": 80, "height": 60, "frames_per_room": 3})
    doc["object_map"].update({"min_detections": 1})  # three frames a room: keep what one of them saw
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.slow
def test_object_map_stage_killed_midway_resumes(tiny_dataset, tmp_path):
    import shutil

    data = tmp_path / "scenes"
    shutil.copytree(tiny_dataset, data)
    params, cache = _tiny_params(tmp_path), tmp_path / "cache"
    env = {**os.environ, "QUESTMAPS_WORK_CACHE": str(cache), "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "flows.object_map", "--scenes", str(data), "--out", str(tmp_path / "objects"),
           "--params", str(params), "--splits"]

    def finished():  # a scene's folder once renamed into place; not a ".<key>.partial-<pid>" being written
        return {p: p.stat().st_mtime_ns for p in cache.glob("object_map/*/row.json")
                if not p.parent.name.startswith(".")}

    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 300
    while time.time() < deadline and not finished():
        if proc.poll() is not None:
            break
        time.sleep(0.2)
    proc.kill()
    proc.wait()
    done = finished()
    assert done, "no scene finished before the kill"
    assert not (tmp_path / "objects" / "object_maps.parquet").exists() or len(done) == 2
    rerun = subprocess.run(cmd, check=False, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    after = finished()
    assert not list(cache.glob("object_map/.*.partial-*"))  # the killed run's half-written folder is gone
    assert len(after) == 2 and all(after[p] == t for p, t in done.items())  # finished work kept
    index = pd.read_parquet(tmp_path / "objects" / "object_maps.parquet")
    assert len(index) == 2
    captions = set()
    for sid in index["scene_id"]:
        captions |= set(pd.read_parquet(tmp_path / "objects" / sid / "objects.parquet")["caption"])
    assert index["objects"].sum() > 0
    assert captions - {"object"}, "generated frames are captioned from the scene's object categories"
    assert not list(cache.glob("object_map/.*partial*"))  # no half-written work left behind


def test_completed_work_is_all_or_nothing(tmp_path):
    from flows.common import completed_work

    dst, calls = tmp_path / "work" / "k", []

    def failing(tmp):
        (tmp / "half.txt").write_text("x")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        completed_work(dst, failing)
    assert not dst.exists() and not list(dst.parent.glob(".*partial*"))  # nothing half-written left

    def produce(tmp):
        calls.append(1)
        (tmp / "out.txt").write_text("done")
        return {"n": 1}

    assert completed_work(dst, produce) == {"n": 1} and completed_work(dst, produce) == {"n": 1}
    assert calls == [1] and (dst / "out.txt").read_text() == "done"


def test_code_fingerprint_follows_the_stage_closure():
    from flows.closure import import_closure
    from flows.common import code_fingerprint

    closure = {p.relative_to(ROOT).as_posix() for p in import_closure("flows.rasterize")}
    assert "questmaps/raster/grid.py" in closure and "questmaps/label/train.py" not in closure
    assert code_fingerprint("flows.rasterize") == code_fingerprint("flows.rasterize")
    assert code_fingerprint("flows.rasterize") != code_fingerprint("flows.object_map")
