"""A synthetic scene's objects as the tagger reports them (questmaps.pipeline.inputs.scene_objects):
the tagger's spurious "wall" and "floor" are dropped as the 3D object map drops them."""

import numpy as np

import questmaps.label.data as label_data
from questmaps.config import load_config
from questmaps.label.data import RoomObjects
from questmaps.pipeline.inputs import scene_objects
from questmaps.scene import Scene
from tests.labeler_fixtures import HashEmbedder


def _rooms(*_, **__):
    caps = [("sofa", "Wall ", "lamp"), ("floor", "bed")]
    out = []
    for k, c in enumerate(caps):
        n = len(c)
        out.append(RoomObjects(key=f"s/{k}", label="unlabeled", captions=c,
                               embeddings=np.full((n, 4), k, np.float32) + np.arange(n)[:, None],
                               centroids=np.c_[np.arange(n) + 10 * k, np.zeros(n), np.zeros(n)].astype(np.float32),
                               area_m2=10.0))
    return out


def test_background_captions_are_dropped_with_their_rows(monkeypatch):
    monkeypatch.setattr(label_data, "rooms_from_scene", _rooms)
    scene = Scene(scene_id="s", points=np.zeros((1, 3), np.float32))
    emb = HashEmbedder(dim=4)
    kept = scene_objects(scene, embedder=emb, seed=0, background=load_config().detections.background)
    assert list(kept.frame["caption"]) == ["sofa", "lamp", "bed"]
    assert kept.centroids[:, 0].tolist() == [0.0, 2.0, 11.0]  # rows stay with their captions
    assert kept.embeddings[:, 0].tolist() == [0.0, 2.0, 2.0]
    assert list(kept.frame["object_id"]) == [0, 1, 2]
    every = scene_objects(scene, embedder=emb, seed=0)
    assert len(every.frame) == 5
