"""Speed of room labeling: compact contrastive inference over a house's rooms, one training
epoch step, and the synthetic tagger. Run: make bench (pytest-benchmark)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from questmaps.label.labeler import RoomLabeler, label_prior_from
from questmaps.label.model import PROFILES, EncoderConfig, RoomEncoder, collate, contrastive_loss
from questmaps.label.tagger import tag_objects

D = 384  # MiniLM width


def _rooms(n: int, rng: np.random.Generator) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        e = rng.normal(size=(int(rng.integers(3, 20)), D)).astype(np.float32)
        out.append(e / np.linalg.norm(e, axis=1, keepdims=True))
    return out


@pytest.fixture(scope="module")
def labeler():
    torch.set_num_threads(1)
    p = PROFILES["compact"]
    enc = RoomEncoder(EncoderConfig(dim=D, layers=p["layers"], heads=p["heads"], ff_mult=p["ff_mult"]))
    phrases = np.random.default_rng(0).normal(size=(23, D)).astype(np.float32)
    phrases /= np.linalg.norm(phrases, axis=1, keepdims=True)
    return RoomLabeler(variant="contrastive", embedder_name="bench", dim=D, phrase_embeddings=phrases,
                       phrase_wording="article", label_prior=label_prior_from([]), encoder=enc)


def test_label_100_rooms(benchmark, labeler):
    rooms = _rooms(100, np.random.default_rng(1))
    res = benchmark(labeler.label_rooms, rooms)
    assert len(res.labels) == 100


def test_training_step_64_rooms(benchmark, labeler):
    enc = labeler.encoder.train()
    opt = torch.optim.AdamW(enc.parameters(), lr=1e-4)
    x, valid = collate(_rooms(64, np.random.default_rng(2)), D)
    y = torch.randint(0, 23, (64,))
    phrases = torch.from_numpy(labeler.phrase_embeddings)

    def step():
        opt.zero_grad()
        loss = contrastive_loss(enc(x, valid)[0], phrases, y, 0.5)
        loss.backward()
        opt.step()
        return float(loss)

    assert np.isfinite(benchmark(step))
    enc.eval()


def test_tag_1000_objects(benchmark):
    cats = ["sofa", "bed", "toilet", "desk", "lamp"] * 200
    tags = benchmark(lambda: tag_objects(cats, rng=np.random.default_rng(0)))
    assert len(tags) > 500
