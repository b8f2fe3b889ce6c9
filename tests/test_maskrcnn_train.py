"""train_segmenter on two tiny scanned scenes: a checkpoint with its meta, resume, bad inputs."""

from __future__ import annotations

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
from synth_fixtures import two_room_scene

from questmaps.config import RasterConfig, SegmenterConfig
from questmaps.errors import CheckpointError, InputError
from questmaps.io.scene_folder import write_scene
from questmaps.segment.maskrcnn.checkpoint import read_checkpoint
from questmaps.segment.maskrcnn.predict import load_segmenter
from questmaps.segment.maskrcnn.train import state_path, train_from_config, train_segmenter

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes")
    rows = []
    for k, split in enumerate(["train", "train", "val"]):
        sc = two_room_scene(points_target=20_000, seed=k)
        write_scene(sc, root / sc.scene_id)
        rows.append({"scene_id": sc.scene_id, "split": split, "seed": k})
    pq.write_table(pa.Table.from_pylist(rows), root / "scenes.parquet")
    return root


def _train(scenes, out, **kw):
    args = {"scenes_dir": scenes, "out": out, "profile": "compact", "mode": "multi", "epochs": 1,
            "batch_size": 2, "lr": 1e-3, "seed": 0, "image_size": 64, "mlflow_run": False, "warmup_steps": 1}
    args.update(kw)
    return train_segmenter(**args)


def test_trains_writes_checkpoint_and_resumes(scenes, tmp_path):
    out = tmp_path / "m.pt"
    _train(scenes, out, epochs=1)
    _, meta = read_checkpoint(out)
    assert meta["mode"] == "multi" and meta["in_channels"] == 3 and meta["image_size"] == 64
    assert meta["trained_on"]["n_scenes"] == 2 and meta["trained_on"]["n_val_scenes"] == 1
    assert meta["epochs_run"] == 1 and "room_ap50" in meta["metrics"]["val"]
    assert state_path(out).is_file()
    _train(scenes, out, epochs=2)  # resumes: one more epoch, not two
    _, meta2 = read_checkpoint(out)
    assert [h["epoch"] for h in meta2["history"]] == [1, 2]
    seg = load_segmenter(out)
    assert seg.name == "maskrcnn:compact:multi"
    with pytest.raises(CheckpointError, match="other settings"):
        _train(scenes, out, epochs=3, lr=5e-4)
    # a pipeline stage starts over instead, keeping the old state aside
    _train(scenes, out, epochs=1, lr=5e-4, stale_state="restart")
    _, meta3 = read_checkpoint(out)
    assert meta3["params"]["lr"] == 5e-4 and [h["epoch"] for h in meta3["history"]] == [1]
    assert state_path(out).with_name(state_path(out).name + ".stale").is_file()


def test_single_channel_run_from_params(scenes, tmp_path):
    section = SegmenterConfig(profile="compact", mode="multi", epochs=1, batch_size=2, lr=1e-3, seed=0,
                              image_size=64, warmup_steps=1, profiles={"compact": {"fpn_channels": 32}})
    out = train_from_config(scenes_dir=scenes, out=tmp_path / "s.pt", segmenter=section, raster=RasterConfig(),
                            mode="single", mlflow_run=False)
    _, meta = read_checkpoint(out)
    assert meta["mode"] == "single" and meta["in_channels"] == 1 and meta["arch"]["fpn_channels"] == 32


def test_bad_inputs(scenes, tmp_path):
    with pytest.raises(InputError, match="scenes folder not found"):
        _train(tmp_path / "nothing", tmp_path / "m.pt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no training scene"):
        _train(tmp_path / "empty", tmp_path / "m.pt")
    with pytest.raises(InputError, match="mode"):
        _train(scenes, tmp_path / "m.pt", mode="rgb")


def test_extra_training_datasets(scenes, tmp_path):
    extra = tmp_path / "extra"
    sc = two_room_scene(points_target=20_000, seed=7)
    write_scene(sc, extra / sc.scene_id)
    pq.write_table(pa.Table.from_pylist([{"scene_id": sc.scene_id, "split": "train", "seed": 7}]),
                   extra / "scenes.parquet")
    out = _train(scenes, tmp_path / "m.pt", extra_scenes_dirs=[extra])
    _, meta = read_checkpoint(out)
    # 2 train scenes of the benchmark + 1 extra; validation still on the benchmark's val scene
    assert meta["trained_on"]["n_scenes"] == 3 and meta["trained_on"]["n_val_scenes"] == 1
    assert meta["trained_on"]["extra_datasets"][0]["dataset"] == "extra"
    # the same dataset twice repeats every scene: refused
    with pytest.raises(InputError, match="more than one training dataset"):
        _train(scenes, tmp_path / "m2.pt", extra_scenes_dirs=[scenes])


def test_extra_dataset_holding_a_validation_scene_is_refused(scenes, tmp_path):
    import shutil

    extra = tmp_path / "leak"
    val_id = [r["scene_id"] for r in pq.read_table(scenes / "scenes.parquet").to_pylist() if r["split"] == "val"][0]
    shutil.copytree(scenes / val_id, extra / val_id)
    pq.write_table(pa.Table.from_pylist([{"scene_id": val_id, "split": "train"}]), extra / "scenes.parquet")
    with pytest.raises(InputError, match="validation scene is also a training scene"):
        _train(scenes, tmp_path / "m.pt", extra_scenes_dirs=[extra])


def test_cli_trains_with_an_extra_dataset(scenes, tmp_path):
    from typer.testing import CliRunner

    from questmaps.cli import app

    extra = tmp_path / "extra"
    sc = two_room_scene(points_target=20_000, seed=9)
    write_scene(sc, extra / sc.scene_id)
    out = tmp_path / "cli.pt"
    params = tmp_path / "params.yaml"
    params.write_text("segmenter:\n  profile: compact\n  mode: multi\n  epochs: 1\n  batch_size: 2\n  lr: 0.001\n"
                      "  seed: 0\n  image_size: 64\n  warmup_steps: 1\nraster: {}\n")
    res = CliRunner().invoke(app, ["train-segmenter", "--scenes", str(scenes), "--extra-scenes", str(extra),
                                   "--out", str(out), "--no-mlflow", "--params", str(params)])
    assert res.exit_code == 0, res.output
    _, meta = read_checkpoint(out)
    assert meta["trained_on"]["n_scenes"] == 3  # no scenes.parquet there: every scene folder of it
    bad = CliRunner().invoke(app, ["train-segmenter", "--scenes", str(scenes), "--extra-scenes",
                                   str(tmp_path / "nowhere"), "--out", str(out), "--no-mlflow", "--params", str(params)])
    assert bad.exit_code != 0 and "scenes folder not found" in bad.output
