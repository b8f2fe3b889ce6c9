"""The train_labeler / evaluate_labeler stages on tiny scene folders, the room data builders, the
objects table, and the CLI commands."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
from typer.testing import CliRunner

from questmaps.config import LabelerConfig
from questmaps.errors import InputError
from questmaps.label.checkpoint import read_checkpoint
from questmaps.label.data import (
    furnished_rooms,
    rooms_from_scene_folders,
    scene_splits,
)
from questmaps.label.evaluate import evaluate_labeler, ordering_checks
from questmaps.label.registry import TRAINED_VARIANTS, load_classifier
from questmaps.label.train import choose_phrase_wording, train_from_config, train_labeler
from questmaps.objects.table import objects_schema, read_objects_table, write_objects_table
from tests.labeler_fixtures import HashEmbedder, write_toy_dataset

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def no_mlflow(monkeypatch):
    monkeypatch.setenv("QUESTMAPS_MLFLOW", "0")


@pytest.fixture(scope="module")
def emb():
    return HashEmbedder()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes")
    write_toy_dataset(root)
    return root


def test_scene_rooms_follow_the_split_and_keep_empty_rooms(dataset, emb):
    assert scene_splits(dataset)["toy_003"] == "val"
    train = rooms_from_scene_folders(dataset, split="train", embedder=emb, seed=0)
    assert len(train) == 9 and all(r.key.split("/")[0] in {"toy_000", "toy_001", "toy_002"} for r in train)
    hall = [r for r in train if r.label == "hallway"]
    assert len(hall) == 3 and all(len(r) == 0 for r in hall)
    again = rooms_from_scene_folders(dataset, split="train", embedder=emb, seed=0)
    assert [r.captions for r in again] == [r.captions for r in train]  # seeded per scene and room
    r = train[0]
    assert r.embeddings.shape == (len(r), emb.dim) and r.centroids.shape == (len(r), 3)
    with pytest.raises(InputError, match="unknown split"):
        rooms_from_scene_folders(dataset, split="dev", embedder=emb)


def test_scene_splits_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        scene_splits(tmp_path / "nowhere")
    pq.write_table(pa.table({"scene_id": ["a"]}), tmp_path / "scenes.parquet")
    with pytest.raises(InputError, match="split"):
        scene_splits(tmp_path)


def test_furnished_rooms(emb):
    rooms = furnished_rooms(30, embedder=emb, seed=3)
    assert len(rooms) == 30 and len({r.label for r in rooms}) > 5
    assert sum(len(r) for r in rooms) > 60 and all(r.area_m2 > 1 for r in rooms)
    assert [r.captions for r in furnished_rooms(5, embedder=emb, seed=3)] == [r.captions for r in rooms[:5]]
    with pytest.raises(InputError):
        furnished_rooms(-1, embedder=emb, seed=0)


def test_choose_phrase_wording(emb):
    rooms = furnished_rooms(40, embedder=emb, seed=4)
    best, scores = choose_phrase_wording(rooms, embedder=emb)
    assert best in scores and scores[best] == max(scores.values())
    with pytest.raises(InputError):
        choose_phrase_wording([], embedder=emb)


def test_unknown_training_labels_are_refused(dataset, emb, tmp_path):
    bad = tmp_path / "bad"
    import shutil

    shutil.copytree(dataset, bad)
    rooms = pq.read_table(bad / "toy_000" / "rooms.parquet").to_pylist()
    rooms[0]["label"] = "throne room"
    pq.write_table(pa.Table.from_pylist(rooms, schema=pq.read_schema(bad / "toy_000" / "rooms.parquet")),
                   bad / "toy_000" / "rooms.parquet")
    with pytest.raises(InputError, match="throne room"):
        train_labeler(variant="averaged", scenes_dir=bad, out=tmp_path / "x.pt", extra_rooms=0, text_embedder=emb)


def test_train_and_evaluate_every_variant(dataset, emb, tmp_path):
    cks = []
    for v in TRAINED_VARIANTS:
        cks.append(train_labeler(variant=v, scenes_dir=dataset, out=tmp_path / f"{v}.pt", extra_rooms=40, epochs=2,
                                 text_embedder=emb, seed=1))
        meta, _ = read_checkpoint(cks[-1])
        assert meta["variant"] == v and meta["embedder"] == emb.name and meta["dim"] == emb.dim
        assert meta["training_data"]["scene_rooms_train"] == 9 and meta["phrase_wording"]
        assert load_classifier(cks[-1], embedder=emb).variant == v
    res = evaluate_labeler(checkpoints=cks, scenes_dir=dataset, out_metrics=tmp_path / "m" / "labeler.json",
                           out_dir=tmp_path / "rep", furnished_test_rooms=30, text_embedder=emb, track=False)
    on_disk = json.loads((tmp_path / "m" / "labeler.json").read_text())
    assert on_disk["n_rooms"] == 6 and set(on_disk["variants"]) == set(TRAINED_VARIANTS) | {"llm"}
    assert on_disk["contrastive"]["f1"] == res["contrastive"]["f1"]  # "contrastive.f1" for DVC / retrain
    assert on_disk["llm"]["status"] == "not run"
    for v in TRAINED_VARIANTS:
        s = res[v]
        assert 0 <= s["f1"] <= 1 and 0 <= s["map"] <= 1 and s["n_empty_rooms"] >= 2  # hallways (+ missed)
        assert (tmp_path / "rep" / f"{v}_confusion.png").is_file()
        assert res["furnished_test"][v]["n_rooms"] == 30
    assert "contrastive_ge_logits" in res["ordering"]
    assert (tmp_path / "rep" / "summary.csv").read_text().count("\n") == 2 * len(TRAINED_VARIANTS) + 2


def test_train_from_config_refuses_unknown_keys(tmp_path):
    with pytest.raises(InputError, match="unknown labeler parameter"):
        train_from_config(LabelerConfig(variant="averaged"), scenes_dir=None, out=tmp_path / "x.pt",
                          overrides={"colour": "blue"})
    with pytest.raises(InputError, match="unknown labeler variant"):
        train_labeler(variant="oracle", scenes_dir=None, out=tmp_path / "x.pt")


def test_evaluate_refuses_mixed_embedders_and_no_rooms(dataset, emb, tmp_path):
    a = train_labeler(variant="averaged", scenes_dir=None, out=tmp_path / "a.pt", extra_rooms=20, text_embedder=emb)
    other = HashEmbedder(name="hash-other")
    b = train_labeler(variant="averaged", scenes_dir=None, out=tmp_path / "b.pt", extra_rooms=20, text_embedder=other)
    from questmaps.errors import CheckpointError

    with pytest.raises(CheckpointError, match="different embedders"):
        evaluate_labeler(checkpoints=[a, b], scenes_dir=dataset, out_metrics=tmp_path / "m.json",
                         out_dir=tmp_path / "r", text_embedder=emb, track=False)
    with pytest.raises(CheckpointError, match="trained on"):
        evaluate_labeler(checkpoints=[b], scenes_dir=dataset, out_metrics=tmp_path / "m.json",
                         out_dir=tmp_path / "r", text_embedder=emb, track=False)
    with pytest.raises(InputError):
        evaluate_labeler(checkpoints=[], scenes_dir=dataset, out_metrics=tmp_path / "m.json",
                         out_dir=tmp_path / "r", text_embedder=emb, track=False)


def test_ordering_checks():
    v = {"contrastive": {"f1": 0.8}, "logits": {"f1": 0.78}, "averaged": {"f1": 0.7},
         "statistical": {"f1": 0.5}, "gnn": {"f1": 0.6}, "embedding": {"f1": 0.65}, "llm": {"status": "not run"}}
    o = ordering_checks(v)
    assert o["best_baseline_f1"] == 0.65 and o["contrastive_ge_logits"] and o["averaged_gt_best_baseline"]
    assert o["ours_10pt_above_best_baseline"] and o["contrastive_f1_ge_0.75"]
    v["embedding"]["f1"] = 0.75
    assert not ordering_checks(v)["ours_10pt_above_best_baseline"]
    assert ordering_checks({})["contrastive_ge_logits"] is None


def test_objects_table_round_trip_and_errors(tmp_path, emb):
    e = emb.encode(["bed", "lamp", "oven"])
    c = np.arange(9, dtype=np.float32).reshape(3, 3)
    p = write_objects_table(tmp_path / "o.parquet", object_ids=[4, 5, 6], room_ids=[0, 0, 1], levels=[0, 0, 1],
                            centroids=c, captions=["bed", "lamp", "oven"], embeddings=e, embedder=emb.name,
                            extra={"category": ["bed", "lamp", "oven"]})
    t = read_objects_table(p, expected_dim=emb.dim, expected_embedder=emb.name)
    assert len(t) == 3 and t.dim == emb.dim and t.embedder == emb.name
    np.testing.assert_allclose(t.embeddings, e)
    np.testing.assert_allclose(t.centroids, c)
    assert t.frame["category"].tolist() == ["bed", "lamp", "oven"] and t.frame["room_id"].tolist() == [0, 0, 1]
    assert pq.read_schema(p).field("embedding").type == objects_schema(emb.dim).field("embedding").type
    with pytest.raises(InputError, match="dimension 48.*expected 384"):
        read_objects_table(p, expected_dim=384)
    with pytest.raises(InputError, match="expected 'minilm"):
        read_objects_table(p, expected_embedder="minilm-l6-v2")
    kw = {"object_ids": [0], "room_ids": [0], "levels": [0], "centroids": np.zeros((1, 3)), "captions": ["bed"], "embedder": "x"}
    with pytest.raises(InputError, match="NaN"):
        write_objects_table(tmp_path / "n.parquet", embeddings=np.full((1, 4), np.nan), **kw)
    with pytest.raises(InputError, match="L2"):
        write_objects_table(tmp_path / "n.parquet", embeddings=np.ones((1, 4)), **kw)
    with pytest.raises(InputError, match="rows"):
        write_objects_table(tmp_path / "n.parquet", embeddings=e, **kw)
    with pytest.raises(InputError, match="unique"):
        write_objects_table(tmp_path / "n.parquet", object_ids=[1, 1], room_ids=[0, 0], levels=[0, 0],
                            centroids=np.zeros((2, 3)), captions=["a", "b"], embeddings=e[:2], embedder="x")
    empty = write_objects_table(tmp_path / "e.parquet", object_ids=[], room_ids=[], levels=[], centroids=np.zeros((0, 3)),
                                captions=[], embeddings=np.zeros((0, 8)), embedder="x")
    assert len(read_objects_table(empty)) == 0 and read_objects_table(empty).dim == 8
    # NaN written by someone else's tool is caught on read
    nan_tab = pq.read_table(p).to_pylist()
    nan_tab[1]["embedding"][0] = float("nan")
    pq.write_table(pa.Table.from_pylist(nan_tab, schema=pq.read_schema(p)), tmp_path / "nan.parquet")
    with pytest.raises(InputError, match="NaN"):
        read_objects_table(tmp_path / "nan.parquet")
    with pytest.raises(InputError, match="not found"):
        read_objects_table(tmp_path / "missing.parquet")
    (tmp_path / "junk.parquet").write_text("junk")
    with pytest.raises(InputError, match="not a readable"):
        read_objects_table(tmp_path / "junk.parquet")
    pq.write_table(pa.table({"object_id": [1]}), tmp_path / "few.parquet")
    with pytest.raises(InputError, match="lacks"):
        read_objects_table(tmp_path / "few.parquet")


def test_cli_train_and_evaluate(dataset, tmp_path, monkeypatch):
    from questmaps import cli

    monkeypatch.setenv("QUESTMAPS_MLFLOW", "0")
    monkeypatch.setattr("questmaps.label.train.build_text_embedder", lambda *a, **k: HashEmbedder())
    monkeypatch.setattr("questmaps.label.evaluate.build_text_embedder", lambda *a, **k: HashEmbedder())
    runner = CliRunner()
    ck = tmp_path / "avg.pt"
    r = runner.invoke(cli.app, ["train-labeler", "--out", str(ck), "--scenes", str(dataset), "--variant", "averaged",
                                "--extra-rooms", "10"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(cli.app, ["evaluate-labeler", str(ck), "--scenes", str(dataset), "--out", str(tmp_path / "m.json"),
                                "--report-dir", str(tmp_path / "rep"), "--furnished-test-rooms", "0"])
    assert r.exit_code == 0, r.output
    assert "averaged" in r.output and "not run" in r.output
    r = runner.invoke(cli.app, ["evaluate-labeler", str(tmp_path / "missing.pt"), "--out", str(tmp_path / "m.json")])
    assert r.exit_code == 2 and "not found" in r.output


def test_runs_are_logged_to_mlflow(dataset, emb, tmp_path, monkeypatch):
    import mlflow

    monkeypatch.setenv("QUESTMAPS_MLFLOW", "1")
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    ck = train_labeler(variant="averaged", scenes_dir=dataset, out=tmp_path / "a.pt", extra_rooms=10, text_embedder=emb)
    evaluate_labeler(checkpoints=[ck], scenes_dir=dataset, out_metrics=tmp_path / "m.json", out_dir=tmp_path / "r",
                     text_embedder=emb)
    mlflow.set_tracking_uri(f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = mlflow.search_runs(experiment_names=["labeler"])
    names = set(runs["tags.mlflow.runName"])
    assert {"train-averaged", "evaluate-averaged", "evaluate-llm"} <= names
    ev = runs[runs["tags.mlflow.runName"] == "evaluate-averaged"].iloc[0]
    assert 0 <= ev["metrics.f1"] <= 1
    tr = runs[runs["tags.mlflow.runName"] == "train-averaged"].iloc[0]
    # the evaluation names the training run and the checkpoint it scored; one ablation tag for both
    assert ev["tags.training_run_id"] == tr["run_id"]
    assert ev["tags.checkpoint_sha256"] == tr["tags.checkpoint_sha256"] and len(tr["tags.checkpoint_sha256"]) == 64
    assert ev["tags.ablation"] == tr["tags.ablation"] == "variant=averaged"


def test_fused_object_maps_are_scored_summarised_and_logged(dataset, emb, tmp_path, monkeypatch):
    """With an objects folder (here each test scene's GT objects written as an objects table), the
    fused scores and their gap reach the JSON, summary.csv and the MLflow evaluation run."""
    import mlflow
    import pandas as pd

    from questmaps.io.scene_folder import read_scene
    from questmaps.label.data import scene_splits
    from questmaps.objects.boxes import OrientedBox
    from questmaps.objects.records import make_records, write_object_records

    objects = tmp_path / "objects"
    for name, split in scene_splits(dataset).items():
        if split != "test":
            continue
        scene = read_scene(dataset / name, load_points=False)
        caps = [o.category for o in scene.objects]
        boxes = [OrientedBox.from_half_extents(o.center, o.rotation, o.half_extents) for o in scene.objects]
        rec = make_records(captions=caps, embeddings=emb.encode(caps), boxes=boxes,
                           levels=[o.level for o in scene.objects], dim=emb.dim)
        write_object_records(rec, objects / name / "objects.parquet", embedder=emb.name)
    monkeypatch.setenv("QUESTMAPS_MLFLOW", "1")
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    ck = train_labeler(variant="averaged", scenes_dir=dataset, out=tmp_path / "a.pt", extra_rooms=10, text_embedder=emb)
    res = evaluate_labeler(checkpoints=[ck], scenes_dir=dataset, out_metrics=tmp_path / "m.json", out_dir=tmp_path / "r",
                           text_embedder=emb, objects_dir=objects)
    fused = res["fused_objects"]["averaged"]
    assert res["fused_objects"]["n_rooms"] == res["n_rooms"] and 0 <= fused["f1"] <= 1
    assert res["fused_gap"]["averaged"] == pytest.approx(res["averaged"]["f1"] - fused["f1"], abs=1e-4)
    summary = pd.read_csv(tmp_path / "r" / "summary.csv")
    row = summary[(summary["set"] == "fused_objects") & (summary["variant"] == "averaged")]
    assert len(row) == 1 and row["f1"].iloc[0] == pytest.approx(fused["f1"], abs=1e-4)
    mlflow.set_tracking_uri(f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = mlflow.search_runs(experiment_names=["labeler"])
    ev = runs[runs["tags.mlflow.runName"] == "evaluate-averaged"].iloc[0]
    assert ev["metrics.fused_f1"] == pytest.approx(fused["f1"]) and "metrics.fused_gap" in ev
