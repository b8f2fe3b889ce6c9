"""Baselines: statistical, embedding-based (sentence + MLP), GNN, zero-shot LLM (not run)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from questmaps.errors import CheckpointError, InputError
from questmaps.label.checkpoint import save_checkpoint
from questmaps.label.data import RoomObjects
from questmaps.label.gnn import GNNLabeler, proximity_edges
from questmaps.label.llm import ZeroShotLLMLabeler, room_prompt
from questmaps.label.registry import load_classifier
from questmaps.label.room_types import LABEL_INDEX
from questmaps.label.sentence_mlp import SentenceMLPLabeler, room_sentence
from questmaps.label.statistical import StatisticalLabeler
from tests.labeler_fixtures import HashEmbedder, toy_rooms

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def emb():
    return HashEmbedder()


def room(label, captions, emb, area=10.0):
    caps = tuple(captions)
    e = emb.encode(list(caps)) if caps else np.zeros((0, emb.dim), np.float32)
    return RoomObjects("t", label, caps, e, np.zeros((len(caps), 3), np.float32) + np.arange(len(caps))[:, None],
                       area)


def test_statistical_counts_and_smoothing(emb):
    train = [room("bedroom", ["Bed", "lamp"], emb), room("bedroom", ["bed"], emb), room("kitchen", ["oven", "lamp"], emb)]
    model = StatisticalLabeler.fit(train)
    assert model.vocabulary == ["bed", "lamp", "oven"]
    b, _k = LABEL_INDEX["bedroom"], LABEL_INDEX["kitchen"]
    # bedroom saw 3 detections (bed x2, lamp), V = 3: p(bed|bedroom) = (2+1)/(3+3)
    assert np.exp(model.log_cond[0, b]) == pytest.approx(3 / 6)
    assert np.exp(model.log_cond[2, b]) == pytest.approx(1 / 6)
    # unseen room type: uniform over the vocabulary
    assert np.exp(model.log_cond[:, LABEL_INDEX["spa"]]) == pytest.approx([1 / 3] * 3)
    res = model.predict_rooms([room(None, ["bed"], emb), room(None, ["oven", "toaster"], emb),
                               room(None, ["toaster"], emb), room(None, [], emb, area=2.0)])
    assert res.labels[:2] == ["bedroom", "kitchen"]
    assert "no known captions" in res.notes[2] and "no objects" in res.notes[3]
    assert res.embeddings.shape == (4, 0)
    with pytest.raises(InputError):
        StatisticalLabeler.fit([room("unlabeled", ["bed"], emb)])


def test_room_sentence():
    assert room_sentence(["chair", "table", "Chair", "lamp"]) == "a room containing 2 x chair, lamp and table"
    assert room_sentence(["bed"]) == "a room containing bed"
    assert room_sentence([]) == "an empty room"
    assert room_prompt(["bed"]) == "A room containing bed. This room is a"


def test_embedding_baseline_trains_and_round_trips(emb, tmp_path):
    model, _hist = SentenceMLPLabeler.fit(toy_rooms(120, emb, seed=0), toy_rooms(40, emb, seed=1), embedder=emb,
                                         epochs=25, lr=3e-3)
    test = toy_rooms(40, emb, seed=2)
    res = model.predict_rooms(test)
    assert np.mean([a == r.label for a, r in zip(res.labels, test)]) >= 0.85
    path = save_checkpoint(tmp_path / "e.pt", meta=model.checkpoint_meta(), state_dict=model.state_dict())
    again = load_classifier(path, embedder=emb)
    assert again.predict_rooms(test).labels == res.labels
    with pytest.raises(CheckpointError, match="needs its text embedder"):
        load_classifier(path).predict_rooms(test)


def test_proximity_edges():
    c = np.array([[0, 0, 0], [1, 0, 0], [10, 0, 0]], float)
    e = proximity_edges(c, radius=2.0)
    pairs = {tuple(x) for x in e.T.tolist()}
    assert pairs == {(0, 1), (1, 0), (1, 2), (2, 1)}  # 2 is far, but joined to its nearest neighbour
    assert proximity_edges(c[:1], radius=2.0).shape == (2, 0)


def test_gnn_trains_and_round_trips(emb, tmp_path):
    model, _ = GNNLabeler.fit(toy_rooms(120, emb, seed=0), toy_rooms(40, emb, seed=1), embedder_name=emb.name,
                              epochs=20, lr=3e-3)
    test = toy_rooms(40, emb, seed=2) + [room(None, [], emb, area=3.0)]
    res = model.predict_rooms(test)
    assert np.mean([a == r.label for a, r in zip(res.labels[:-1], test[:-1])]) >= 0.85
    assert "no objects" in res.notes[-1]
    path = save_checkpoint(tmp_path / "g.pt", meta=model.checkpoint_meta(), state_dict=model.state_dict())
    assert load_classifier(path).predict_rooms(test).labels == res.labels
    with pytest.raises(InputError, match="expected 48"):
        model.predict_rooms([room(None, ["bed"], HashEmbedder(dim=8))])


def test_llm_needs_a_local_model(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        ZeroShotLLMLabeler(model_dir=tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CheckpointError, match="not a loadable"):
        ZeroShotLLMLabeler(model_dir=tmp_path / "empty")


def _tiny_causal_lm(folder):
    """A 1-layer GPT-2 with a word-level tokenizer, saved like a user's local model folder."""
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import GPT2Config, GPT2LMHeadModel, PreTrainedTokenizerFast

    from questmaps.label.room_types import ROOM_LABELS

    words = {"[UNK]", "[PAD]", "A", "a", "room", "containing", "This", "is", ".", ",", "and", "bed", "oven"}
    words |= {w for label in ROOM_LABELS for w in label.split()}
    vocab = {w: i for i, w in enumerate(sorted(words))}
    tok = Tokenizer(models.WordLevel(vocab, unk_token="[UNK]"))
    tok.pre_tokenizer = pre_tokenizers.Sequence([pre_tokenizers.WhitespaceSplit(), pre_tokenizers.Punctuation()])
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, unk_token="[UNK]", pad_token="[PAD]")
    fast.save_pretrained(folder)
    torch.manual_seed(0)
    GPT2LMHeadModel(GPT2Config(vocab_size=len(vocab), n_positions=64, n_embd=16, n_layer=1, n_head=2)).save_pretrained(folder)


def test_llm_scores_every_label_with_a_local_model(tmp_path, emb):
    _tiny_causal_lm(tmp_path / "lm")
    llm = ZeroShotLLMLabeler(model_dir=tmp_path / "lm")
    scores = llm.label_scores(room_prompt(["bed"]))
    assert scores.shape == (23,) and np.isfinite(scores).all() and np.ptp(scores) > 0
    res = llm.predict_rooms([room(None, ["bed", "oven"], emb), room(None, [], emb, area=5.0)])
    assert res.probs.shape == (2, 23) and np.allclose(res.probs.sum(1), 1, atol=1e-5)
    assert "no objects" in res.notes[1]
