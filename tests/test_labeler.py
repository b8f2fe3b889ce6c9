"""RoomLabeler: training the contrastive/logits encoder, inference contract, checkpoints, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from questmaps.errors import CheckpointError, InputError
from questmaps.label import UNKNOWN_LABEL, load_labeler
from questmaps.label.checkpoint import read_checkpoint, save_checkpoint
from questmaps.label.encoder_fit import fit_room_labeler
from questmaps.label.labeler import RoomLabeler, label_prior_from
from questmaps.label.model import (
    EncoderConfig,
    RoomEncoder,
    collate,
    contrastive_loss,
    pool_objects,
)
from questmaps.label.room_types import LABEL_INDEX, ROOM_LABELS
from tests.labeler_fixtures import HashEmbedder, toy_rooms

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def emb():
    return HashEmbedder()


@pytest.fixture(scope="module")
def phrases(emb):
    return emb.encode([f"a {label}" for label in ROOM_LABELS])


@pytest.fixture(scope="module")
def trained(emb, phrases):
    train, val = toy_rooms(160, emb, seed=0), toy_rooms(40, emb, seed=1)
    lab, hist = fit_room_labeler(train, val, variant="contrastive", embedder_name=emb.name, phrase_embeddings=phrases,
                                 phrase_wording="article", epochs=12, lr=2e-3, layers=1, seed=0)
    return lab, hist


def accuracy(lab, rooms):
    res = lab.predict_rooms(rooms)
    return np.mean([a == r.label for a, r in zip(res.labels, rooms)]), res


def test_encoder_shapes_and_padding_mask():
    torch.manual_seed(0)
    enc = RoomEncoder(EncoderConfig(dim=16, layers=1, heads=2, dropout=0.0)).eval()
    a = np.random.default_rng(0).normal(size=(3, 16)).astype(np.float32)
    x, valid = collate([a, a[:1]], 16)
    assert x.shape == (2, 3, 16) and valid.tolist() == [[True] * 3, [True, False, False]]
    e, logits = enc(x, valid)
    assert e.shape == (2, 16) and logits is None
    # padding must not change a room's output
    e_alone, _ = enc(*collate([a[:1]], 16))
    torch.testing.assert_close(e[1], e_alone[0], atol=1e-5, rtol=1e-4)
    with pytest.raises(InputError, match="divisible"):
        RoomEncoder(EncoderConfig(dim=10, heads=3))


def test_contrastive_loss_prefers_the_true_phrase():
    phrases = torch.nn.functional.normalize(torch.randn(23, 8), dim=1)
    target = torch.tensor([3])
    assert contrastive_loss(phrases[3:4] * 5, phrases, target, 0.5) < contrastive_loss(phrases[4:5], phrases, target, 0.5)


def test_contrastive_training_learns_and_lives_in_text_space(trained, emb, phrases):
    lab, hist = trained
    acc, res = accuracy(lab, toy_rooms(60, emb, seed=2))
    assert acc >= 0.9, hist.val_accuracy
    assert hist.val_accuracy[-1] >= hist.val_accuracy[0]
    np.testing.assert_allclose(np.linalg.norm(res.embeddings, axis=1), 1.0, atol=1e-5)
    # the room embedding is closest to its own label's phrase (text space)
    idx = (res.embeddings @ phrases.T).argmax(1)
    assert [ROOM_LABELS[i] for i in idx] == res.labels
    assert res.probs.shape == (60, 23) and np.allclose(res.probs.sum(1), 1, atol=1e-5)
    assert np.allclose(res.scores, res.probs.max(1), atol=1e-6)


def test_logits_variant_trains(emb, phrases):
    train, val = toy_rooms(120, emb, seed=3), toy_rooms(40, emb, seed=4)
    lab, _ = fit_room_labeler(train, val, variant="logits", embedder_name=emb.name, phrase_embeddings=phrases,
                              phrase_wording="article", epochs=10, lr=2e-3, layers=1)
    acc, _ = accuracy(lab, toy_rooms(40, emb, seed=5))
    assert acc >= 0.85
    with pytest.raises(InputError):
        fit_room_labeler(train, val, variant="gnn", embedder_name=emb.name, phrase_embeddings=phrases,
                         phrase_wording="article")


def test_checkpoint_round_trip(trained, emb, tmp_path):
    lab, _ = trained
    path = save_checkpoint(tmp_path / "lab.pt", meta=lab.checkpoint_meta(), state_dict=lab.state_dict())
    again = load_labeler(path, embedder_name=emb.name, dim=emb.dim)
    assert (again.variant, again.embedder_name, again.dim) == ("contrastive", emb.name, emb.dim)
    rooms = toy_rooms(10, emb, seed=6)
    a, b = lab.predict_rooms(rooms), again.predict_rooms(rooms)
    assert a.labels == b.labels
    np.testing.assert_allclose(a.embeddings, b.embeddings, atol=1e-5)
    meta, _ = read_checkpoint(path)
    assert meta["phrase_wording"] == "article" and meta["schema_version"] and meta["created"]


def test_checkpoint_mismatches(trained, emb, tmp_path):
    lab, _ = trained
    path = save_checkpoint(tmp_path / "lab.pt", meta=lab.checkpoint_meta(), state_dict=lab.state_dict())
    with pytest.raises(CheckpointError, match="trained on 'hash-test'"):
        load_labeler(path, embedder_name="minilm-l6-v2")
    with pytest.raises(CheckpointError, match="384-d"):
        load_labeler(path, dim=384)
    with pytest.raises(CheckpointError):
        lab.check_embedder(HashEmbedder(dim=48, name="other"))
    with pytest.raises(CheckpointError, match="not found"):
        load_labeler(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"\x00garbage")
    with pytest.raises(CheckpointError, match="not a readable"):
        load_labeler(junk)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(2)}, foreign)
    with pytest.raises(CheckpointError, match="not a questmaps labeler"):
        load_labeler(foreign)
    stat = save_checkpoint(tmp_path / "stat.pt", meta={"variant": "statistical", "embedder": emb.name, "dim": 48},
                           state_dict={})
    with pytest.raises(CheckpointError, match="baseline"):
        load_labeler(stat)


def test_empty_rooms_get_the_documented_fallback(trained, emb):
    lab, _ = trained
    rooms = [np.zeros((0, emb.dim), np.float32), emb.encode(["bed", "nightstand"])]
    res = lab.label_rooms(rooms)
    assert res.labels[0] == UNKNOWN_LABEL and res.scores[0] == 0
    assert np.all(res.embeddings[0] == 0) and "no objects" in res.notes[0]
    np.testing.assert_allclose(res.probs[0], lab.label_prior, atol=1e-6)
    assert res.labels[1] == "bedroom"
    # with the area: a type whose typical size fits (tiny -> closet, never garage)
    res = lab.label_rooms([np.zeros((0, emb.dim), np.float32)] * 2, areas_m2=[2.0, 35.0])
    assert res.labels[0] in ROOM_LABELS and res.labels[0] != "garage"
    assert res.probs[0, LABEL_INDEX["closet"]] > res.probs[1, LABEL_INDEX["closet"]]
    assert "area" in res.notes[0]
    assert lab.label_rooms([]).labels == []


def test_bad_object_embeddings(trained, emb):
    lab, _ = trained
    with pytest.raises(InputError, match="room 1: object embeddings are 384-d"):
        lab.label_rooms([emb.encode(["bed"]), np.ones((2, 384), np.float32)])
    bad = emb.encode(["bed", "lamp"])
    bad[1, 3] = np.nan
    with pytest.raises(InputError, match="room 0: .*NaN"):
        lab.label_rooms([bad])
    with pytest.raises(InputError, match="all zeros"):
        lab.label_rooms([np.zeros((1, emb.dim), np.float32)])
    with pytest.raises(InputError, match="list"):
        lab.label_rooms(emb.encode(["bed"]))
    with pytest.raises(InputError, match="areas"):
        lab.label_rooms([emb.encode(["bed"])], areas_m2=[1.0, 2.0])


def test_crowded_rooms_are_pooled_not_truncated(trained, emb):
    lab, _ = trained
    many = emb.encode([f"kitchen item {i}" for i in range(150)] + ["oven"] * 50 + ["refrigerator"] * 50)
    res = lab.label_rooms([many])
    assert "pooled into 64" in res.notes[0]
    pooled = pool_objects(many, 64)
    assert pooled.shape == (64, emb.dim)
    np.testing.assert_allclose(np.linalg.norm(pooled, axis=1), 1.0, atol=1e-5)
    small = many[:10]
    assert pool_objects(small, 64) is small


def test_averaged_variant_needs_no_training(emb, phrases):
    lab = RoomLabeler(variant="averaged", embedder_name=emb.name, dim=emb.dim, phrase_embeddings=phrases,
                      phrase_wording="article", label_prior=label_prior_from([]))
    res = lab.label_rooms([emb.encode(["kitchen sink", "kitchen cabinet"])])
    assert res.labels == ["kitchen"]
    with pytest.raises(CheckpointError):
        RoomLabeler(variant="contrastive", embedder_name=emb.name, dim=emb.dim, phrase_embeddings=phrases,
                    phrase_wording="article", label_prior=label_prior_from([]))


def test_label_prior_is_smoothed():
    p = label_prior_from(["bedroom", "bedroom", "not a room"])
    assert p.shape == (23,) and p.min() > 0 and p.argmax() == LABEL_INDEX["bedroom"]
    assert p.sum() == pytest.approx(1.0)
