"""The config's ``map.runtime`` reaches every text encoder built for queries, the viewer and the
object map, not only the map's own (``questmaps.runtime``)."""

import numpy as np
from map_fakes import WordEmbedder, corridor_bundle
from serve_fixtures import write

import questmaps.embed as embed
from questmaps.objects.detect_config import DetectConfig, build_detectors
from questmaps.serve.catalog import build_catalog
from questmaps.topomap.query import TopoMap


class _Spy:
    """Stands in for ``build_text_embedder``: records the runtime asked for."""

    def __init__(self):
        self.runtimes = []

    def __call__(self, name="minilm", *, runtime="auto", **_):
        self.runtimes.append(runtime)
        emb = WordEmbedder()
        emb.name = name  # the bundle's recorded embedder name
        return emb


def test_topomap_builds_its_embedder_where_runtime_says(monkeypatch):
    spy = _Spy()
    monkeypatch.setattr(embed, "build_text_embedder", spy)
    bundle = corridor_bundle(3)
    tm = TopoMap(bundle, runtime="torch")
    hits = tm.query("stove", top_k=1)
    assert spy.runtimes == ["torch"] and len(hits) == 1
    TopoMap(bundle).query("stove", top_k=1)
    assert spy.runtimes == ["torch", "auto"]


def test_viewer_catalog_passes_runtime(monkeypatch, tmp_path):
    spy = _Spy()
    monkeypatch.setattr(embed, "build_text_embedder", spy)
    write(corridor_bundle(2), tmp_path / "b")
    build_catalog(tmp_path / "b", runtime="onnx")
    assert spy.runtimes == ["onnx"]


def test_caption_features_build_the_encoder_where_runtime_says(monkeypatch):
    spy = _Spy()
    monkeypatch.setattr(embed, "build_text_embedder", spy)
    _, feats = build_detectors(DetectConfig(), categories={1: "chair"}, runtime="torch")
    assert spy.runtimes == ["torch"]
    assert np.isfinite(feats.embedder.encode(["chair"])).all()
