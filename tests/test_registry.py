"""The model registry in use (questmaps.registry): versions only when a checkpoint changed,
challenger/champion aliases, models:/ URIs resolved for `questmaps map`, and pyfunc models that
predict. Every test has its own sqlite store and download cache."""

from __future__ import annotations

import pandas as pd
import pytest
from synth_fixtures import two_room_scene
from typer.testing import CliRunner

from questmaps.errors import CheckpointError
from questmaps.registry import Registration, file_sha256, register_checkpoint, resolve_checkpoint
from questmaps.tracking import start_run

runner = CliRunner()


@pytest.fixture(scope="module")
def empty_store(tmp_path_factory):
    """A new sqlite store with its tables made once (MLflow's migrations take seconds)."""
    import subprocess
    import sys

    db = tmp_path_factory.mktemp("store") / "mlflow.db"
    code = "import sys, mlflow; mlflow.set_tracking_uri('sqlite:///' + sys.argv[1]); mlflow.search_experiments()"
    subprocess.run([sys.executable, "-c", code, str(db)], check=True, capture_output=True)
    return db


@pytest.fixture
def store(tmp_path, monkeypatch, empty_store):
    import shutil

    shutil.copy(empty_store, tmp_path / "mlflow.db")
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    monkeypatch.setenv("QUESTMAPS_REGISTRY_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _register(path, value, *, name="seg", content=None, **kw) -> Registration:
    if content is not None:
        path.write_bytes(content)
    with start_run(experiment="reg", run_name=f"v{value}"):
        return register_checkpoint(name=name, checkpoint=path, metric="ap", value=value, **kw)


def _aliases(name="seg") -> dict[str, int]:
    from mlflow.tracking import MlflowClient

    return {a: int(v) for a, v in MlflowClient().get_registered_model(name).aliases.items()}


@pytest.fixture(scope="module")
def tiny_segmenter(tmp_path_factory):
    """An untrained compact Mask R-CNN checkpoint at 64 px and a two-room scene folder."""
    import torch

    from questmaps.io.scene_folder import write_scene
    from questmaps.segment.maskrcnn.checkpoint import save_checkpoint
    from questmaps.segment.maskrcnn.model import build_maskrcnn, resolve_arch

    tmp = tmp_path_factory.mktemp("tiny")
    # the same weights whatever ran before in the process (an untrained network's scores sit near
    # the thresholds, so the comparison below should not hang on the global generator's state)
    with torch.random.fork_rng():
        torch.manual_seed(0)
        net = build_maskrcnn(profile="compact", in_channels=3, image_size=64)
    ck = save_checkpoint(net, {"profile": "compact", "mode": "multi", "in_channels": 3, "image_size": 64,
                               "max_cell_m": 0.1, "classes": ["background", "room", "transition"],
                               "arch": resolve_arch("compact").to_dict()}, tmp / "segmenter-compact-multi.pt")
    return ck, write_scene(two_room_scene(points_target=20_000), tmp / "scene")


def test_new_versions_are_challengers_and_champion_only_when_better(store):
    ck = store / "model.pt"
    got = [_register(ck, v, content=f"weights {v}".encode()) for v in (0.5, 0.4, 0.7)]
    assert [(r.version, r.promoted, r.registered) for r in got] == [(1, True, True), (2, False, True), (3, True, True)]
    assert "does not beat champion version 1" in got[1].why
    assert _aliases() == {"champion": 3, "challenger": 3}
    _register(ck, 0.6, content=b"weights 0.6")
    assert _aliases() == {"champion": 3, "challenger": 4}


def test_an_unchanged_checkpoint_is_not_registered_again(store):
    from mlflow.tracking import MlflowClient

    ck = store / "model.pt"
    first = _register(ck, 0.5, content=b"weights")
    again = _register(ck, 0.9)  # same bytes, a better figure: still nothing new to register
    assert (again.version, again.promoted, again.registered) == (1, False, False)
    assert "unchanged since version 1" in again.why
    assert len(MlflowClient().search_model_versions("name='seg'")) == 1
    tags = MlflowClient().get_model_version("seg", "1").tags
    assert tags["checkpoint_sha256"] == file_sha256(ck) and tags["kind"] == "segmenter"
    assert first.registered and _register(ck, 0.4, content=b"other").registered


def test_a_champion_measured_another_way_is_rescored_the_current_way(store):
    from mlflow.tracking import MlflowClient

    ck = store / "model.pt"
    _register(ck, 0.9, content=b"v1", protocol="old")
    seen = []

    def rescore(path):  # the champion's own checkpoint, downloaded from the registry
        seen.append(path.read_bytes())
        return 0.8

    lower = _register(ck, 0.7, content=b"v2", protocol="new", rescore=rescore)
    assert seen == [b"v1"] and not lower.promoted and _aliases()["champion"] == 1
    tags = MlflowClient().get_model_version("seg", "1").tags
    assert (tags["ap"], tags["protocol"]) == ("0.8", "new") and tags["rescored_from"] == "0.9 by old"
    assert _register(ck, 0.85, content=b"v3", protocol="new", rescore=rescore).promoted
    assert len(seen) == 1  # the champion is now measured the current way: no second rescoring


def test_without_rescoring_another_protocol_is_not_compared(store):
    from mlflow.tracking import MlflowClient

    ck = store / "model.pt"
    _register(ck, 0.9, content=b"v1")
    assert _register(ck, 0.6, content=b"v2", protocol="b").promoted
    assert "not comparable" in MlflowClient().get_model_version("seg", "2").tags["promoted_because"]


def test_models_uri_resolves_to_the_checkpoint_and_is_cached(store, monkeypatch):
    ck = store / "model.pt"
    _register(ck, 0.5, content=b"first")
    _register(ck, 0.4, content=b"second")
    champion = resolve_checkpoint("models:/seg@champion")
    assert champion.read_bytes() == b"first" and (store / "cache") in champion.parents
    assert resolve_checkpoint("models:/seg@challenger").read_bytes() == b"second"
    assert resolve_checkpoint("models:/seg/2").read_bytes() == b"second"
    import mlflow.artifacts

    def no_download(**kw):
        raise AssertionError("downloaded again")

    monkeypatch.setattr(mlflow.artifacts, "download_artifacts", no_download)
    assert resolve_checkpoint("models:/seg@champion") == champion


@pytest.mark.parametrize(("uri", "message"), [
    ("models:/seg@nope", "has no alias 'nope' (aliases: challenger, champion)"),
    ("models:/seg/7", "has no version 7"),
    ("models:/other@champion", "no registered model 'other'"),
    ("models:/seg", "not a registry model URI"),
])
def test_bad_models_uris_name_the_problem(store, uri, message):
    _register(store / "model.pt", 0.5, content=b"w")
    with pytest.raises(CheckpointError, match=message.replace("(", r"\(").replace(")", r"\)")):
        resolve_checkpoint(uri)


def test_no_store_is_refused_without_creating_one(tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'absent.db'}")
    with pytest.raises(CheckpointError, match="no MLflow store at"):
        resolve_checkpoint("models:/seg@champion")
    assert not (tmp_path / "absent.db").exists()


def test_an_unreachable_tracking_server_is_named(monkeypatch):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"http://127.0.0.1:{port}")  # nothing listens there
    with pytest.raises(CheckpointError, match=f"tracking server at http://127.0.0.1:{port} unreachable"):
        resolve_checkpoint("models:/seg@champion")


def test_registered_segmenter_predicts_as_the_library_does(store, tiny_segmenter):
    import mlflow.pyfunc

    from questmaps.config import load_config
    from questmaps.registry.pyfunc import segment_scene
    from questmaps.segment.build import build_segmenter

    ck, scene = tiny_segmenter
    with start_run(experiment="reg", run_name="seg"):
        register_checkpoint(name="questmaps-segmenter-compact-multi", checkpoint=ck, metric="room_ap50", value=0.1)
    fast = {"kind": "segmenter", "tta": False, "align": False}  # an untrained network: keep it quick
    model = mlflow.pyfunc.load_model("models:/questmaps-segmenter-compact-multi@champion", model_config=fast)
    got = model.predict(pd.DataFrame({"path": [str(scene)]}))
    assert list(got.columns) == ["path", "level", "kind", "id", "score", "polygon_wkt", "room_a", "room_b"]
    config = load_config()
    from dataclasses import asdict

    seg = build_segmenter(config, name="maskrcnn", checkpoint=ck, tta=False, align=False, doorway_network=False)
    want = segment_scene(seg, scene, raster=asdict(config.raster))
    assert got.to_dict("records") == pd.DataFrame(want, columns=got.columns).to_dict("records")


def test_registered_labeler_predicts_room_labels(store, tmp_path):
    import mlflow.pyfunc
    import numpy as np

    from questmaps.embed import build_text_embedder, room_phrase_embeddings
    from questmaps.label.checkpoint import save_checkpoint
    from questmaps.label.labeler import RoomLabeler
    from questmaps.label.room_types import room_types

    emb = build_text_embedder("minilm")
    prior = np.array([t.frequency for t in room_types()], np.float64)
    lab = RoomLabeler(variant="averaged", embedder_name=emb.name, dim=emb.dim,
                      phrase_embeddings=room_phrase_embeddings(emb), phrase_wording="article",
                      label_prior=prior / prior.sum())
    ck = save_checkpoint(tmp_path / "labeler.pt", meta=lab.checkpoint_meta(), state_dict=lab.state_dict())
    with start_run(experiment="reg", run_name="lab"):
        reg = register_checkpoint(name="questmaps-labeler-compact-averaged", checkpoint=ck, metric="f1", value=0.3)
    assert reg.promoted
    model = mlflow.pyfunc.load_model("models:/questmaps-labeler-compact-averaged@champion")
    got = model.predict(pd.DataFrame({"objects": [["toilet", "sink", "shower", "bathtub"], ["bed", "pillow"], []],
                                      "area_m2": [4.0, 12.0, 9.0]}))
    assert list(got.columns) == ["label", "score"] and len(got) == 3
    assert got["label"][0] == "bathroom" and got["label"][1] == "bedroom"


def test_map_loads_the_segmenter_from_the_registry(store, tiny_segmenter):
    from questmaps.cli import app

    ck, scene = tiny_segmenter
    with start_run(experiment="reg", run_name="seg"):
        register_checkpoint(name="questmaps-segmenter-compact-multi", checkpoint=ck, metric="room_ap50", value=0.1)
    uri = "models:/questmaps-segmenter-compact-multi@champion"
    params = store / "params.yaml"
    params.write_text("segmenter:\n  tta: {enabled: false}\n  align: {enabled: false}\n")
    res = runner.invoke(app, ["map", str(scene), "--out", str(store / "bundle"), "--segmenter", "maskrcnn",
                              "--model", uri, "--params", str(params), "--no-pictures"])
    assert res.exit_code == 0, res.output
    import json

    meta = json.loads((store / "bundle" / "bundle.json").read_text())
    assert meta["segmenter_model"].startswith("maskrcnn (segmenter-compact-multi.pt")
    bad = runner.invoke(app, ["map", str(scene), "--out", str(store / "b2"), "--segmenter", "maskrcnn",
                              "--model", "models:/questmaps-segmenter-compact-multi@gold"])
    assert bad.exit_code != 0
    assert "has no alias 'gold'" in bad.output and "Traceback" not in bad.output
    bad = runner.invoke(app, ["map", str(scene), "--out", str(store / "b3"), "--labeler-model", "models:/nope@champion"])
    assert bad.exit_code != 0 and "no registered model 'nope'" in bad.output


def test_evaluation_tags_name_the_training_run_and_share_its_ablation_axes(store):
    from questmaps.tracking import ablation_tags, checkpoint_tags, scored_checkpoint_tags

    ck = store / "segmenter-compact-single.pt"
    ck.write_bytes(b"single-channel weights")
    with start_run(experiment="segmenter", run_name="train-compact-single",
                   tags={"stage": "train_segmenter", **ablation_tags(channels="single", augment=False)}) as run:
        run.set_tags(checkpoint_tags(ck))
        import mlflow

        trained = mlflow.active_run().info.run_id
    tags = scored_checkpoint_tags(ck, experiment="segmenter", channels="single", align=True)
    assert tags["training_run_id"] == trained and tags["checkpoint_sha256"] == file_sha256(ck)
    assert tags["ablation"] == "channels=single, augment=false, align=true"
    assert (tags["ablation.channels"], tags["ablation.align"]) == ("single", "true")
    other = store / "other.pt"
    other.write_bytes(b"never trained here")
    assert "training_run_id" not in scored_checkpoint_tags(other, experiment="segmenter", channels="multi")
    assert scored_checkpoint_tags(store / "missing.pt", experiment="segmenter", channels="multi") == {
        "ablation": "channels=multi", "ablation.channels": "multi"}
