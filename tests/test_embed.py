"""Text embedders (MiniLM bundled, open_clip with user weights) and room phrases."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from questmaps.embed import (
    build_text_embedder,
    phrase_wordings,
    room_phrase_embeddings,
    room_phrases,
)
from questmaps.errors import CheckpointError, InputError
from questmaps.label.room_types import ROOM_LABELS


@pytest.fixture(scope="module")
def minilm():
    torch.set_num_threads(1)
    return build_text_embedder("minilm")


def test_minilm_shapes_norms_and_cache(minilm):
    assert minilm.name == "minilm-l6-v2" and minilm.dim == 384
    e = minilm.encode(["a bed", "a bed", "an oven"])
    assert e.shape == (3, 384) and e.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(e[0], e[1])
    assert "a bed" in minilm._cache
    assert minilm.encode([]).shape == (0, 384)


def test_minilm_matches_the_sentence_transformer_pipeline(minilm):
    """The direct transformers path gives SentenceTransformer.encode's numbers, in input order,
    for one text, a batch with padding and a batch larger than the encoder's batch size."""
    from sentence_transformers import SentenceTransformer

    ref = SentenceTransformer(str(minilm.path), device="cpu")
    texts = ["where can I wash my hands", "bed", "a long query about a room with a sofa, a tv and a rug"]
    texts += [f"object number {i} " + "word " * (i % 7) for i in range(70)]
    want = ref.encode(texts, normalize_embeddings=True, convert_to_numpy=True, show_progress_bar=False)
    np.testing.assert_allclose(minilm._encode_batch(texts), want, atol=2e-5)
    np.testing.assert_allclose(minilm._encode_direct(texts[:1])[0], want[0], atol=2e-5)
    long = " ".join(["kitchen"] * 400)  # cut at max_seq_length tokens, as the reference
    np.testing.assert_allclose(minilm._encode_direct([long])[0], ref.encode([long])[0], atol=2e-5)


def test_minilm_meaning(minilm):
    e = minilm.encode(["couch", "sofa", "refrigerator"])
    assert e[0] @ e[1] > e[0] @ e[2]


def test_encode_rejects_a_bare_string_and_non_strings(minilm):
    with pytest.raises(InputError):
        minilm.encode("a bed")
    with pytest.raises(InputError):
        minilm.encode(["a bed", 3])


def test_unknown_embedder():
    with pytest.raises(InputError, match="unknown text embedder"):
        build_text_embedder("word2vec")


def test_clip_needs_an_existing_weights_file(tmp_path):
    with pytest.raises(CheckpointError, match="needs a weights file"):
        build_text_embedder("clip")
    with pytest.raises(CheckpointError, match="not found"):
        build_text_embedder("clip", weights=tmp_path / "missing.pt")


@pytest.fixture(scope="module")
def tiny_clip(tmp_path_factory):
    """A tiny open_clip model config (random weights saved to a file, as a user would supply)."""
    import open_clip

    d = tmp_path_factory.mktemp("clip")
    cfg = {"embed_dim": 32, "vision_cfg": {"image_size": 32, "layers": 1, "width": 32, "head_width": 16, "patch_size": 16},
           "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1}}
    (d / "tiny-test-clip.json").write_text(json.dumps(cfg))
    open_clip.add_model_config(d / "tiny-test-clip.json")
    model = open_clip.create_model("tiny-test-clip", pretrained=None)
    torch.save(model.state_dict(), d / "weights.pt")
    return d / "weights.pt"


def test_clip_text_and_image_towers(tiny_clip, tmp_path):
    from questmaps.embed.image import OpenClipImageEmbedder

    emb = build_text_embedder("clip", weights=tiny_clip, model_name="tiny-test-clip")
    assert emb.name == "open_clip:tiny-test-clip" and emb.dim == 32
    e = emb.encode(["a kitchen", "a bedroom"])
    assert e.shape == (2, 32)
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0, atol=1e-5)
    # the name stored in checkpoints rebuilds the same space
    again = build_text_embedder(emb.name, weights=tiny_clip)
    np.testing.assert_allclose(again.encode(["a kitchen"]), e[:1], atol=1e-6)
    img = OpenClipImageEmbedder(weights=tiny_clip, model_name="tiny-test-clip")
    crops = [np.zeros((40, 30, 3), np.uint8), np.full((20, 20, 3), 200, np.uint8)]
    v = img.encode(crops)
    assert v.shape == (2, 32) and img.name == emb.name
    with pytest.raises(InputError):
        img.encode([np.zeros((10, 10), np.uint8)])
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot load"):
        build_text_embedder("clip", weights=bad, model_name="tiny-test-clip")


def test_room_phrases():
    assert set(phrase_wordings()) >= {"bare", "article", "photo", "purpose"}
    for w in phrase_wordings():
        p = room_phrases(w)
        assert len(p) == len(ROOM_LABELS) == 23
    assert room_phrases("bare")[ROOM_LABELS.index("kitchen")] == "kitchen"
    with pytest.raises(InputError, match="unknown phrase wording"):
        room_phrases("poetic")


def test_room_phrase_embeddings(minilm):
    p = room_phrase_embeddings(minilm, "article")
    assert p.shape == (23, 384)
    q = minilm.encode(["a place to cook"])[0]
    assert ROOM_LABELS[int(np.argmax(p @ q))] == "kitchen"
