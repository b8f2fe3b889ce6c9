"""Feature extractors (captions through the tagger + a text embedder; open_clip crops) and
per-frame detection with ConceptGraphs' mask filters."""

from __future__ import annotations

import json
import zlib

import numpy as np
import pytest
import torch

from questmaps.errors import CheckpointError, InputError
from questmaps.io.frames import Frame, intrinsics_matrix
from questmaps.label.tagger import tagger_vocabulary
from questmaps.objects.detect import DetectStats, detect_frame
from questmaps.objects.detect_config import DetectConfig, build_detectors
from questmaps.objects.features import (
    FeatureExtractor,
    build_feature_extractor,
    categories_of_objects,
    mask_boxes,
)
from questmaps.objects.masks import build_mask_generator
from questmaps.scene import ObjectGT

H, W = 40, 60


class HashEmbedder:
    """A stand-in text embedder: a fixed random unit vector per string."""

    name, dim = "hash-8", 8

    def __init__(self):
        self.calls = 0

    def encode(self, texts):
        self.calls += 1
        rows = [np.random.default_rng(zlib.crc32(t.encode())).normal(size=8) for t in texts]
        v = np.asarray(rows, np.float32).reshape(-1, 8)
        return v / np.linalg.norm(v, axis=1, keepdims=True)


def _frame(fid: str = "000000") -> Frame:
    ids = np.zeros((H, W), np.uint16)
    ids[5:25, 5:25] = 1
    ids[5:25, 30:50] = 2
    return Frame(id=fid, color=np.full((H, W, 3), 90, np.uint8),
                 depth_m=np.full((H, W), 2.0, np.float32), pose=np.eye(4),
                 K=intrinsics_matrix(50, 50, W / 2, H / 2), instances=ids)


def _masks(frame):
    return build_mask_generator("provided").masks(frame)


def test_caption_features_follow_the_tagger():
    cats = categories_of_objects([ObjectGT(0, 0, 0, "bed", np.zeros(3), np.eye(3), np.ones(3)),
                                  ObjectGT(1, 0, 0, "bathtub", np.zeros(3), np.eye(3), np.ones(3))])
    assert cats == {1: "bed", 2: "bathtub"}
    emb = HashEmbedder()
    fx = build_feature_extractor("caption", categories=cats, embedder=emb, wrong_rate=0.0,
                                 near_miss_rate=0.0, attribute_rate=0.0)
    assert isinstance(fx, FeatureExtractor) and fx.name == "hash-8" and fx.dim == 8
    feats, caps = fx.features(_frame(), _masks(_frame()))
    vocab = tagger_vocabulary()
    assert caps[0] in vocab.synonyms["bed"] and caps[1] in vocab.synonyms["bathtub"]
    assert feats.shape == (2, 8) and feats.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(feats, axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(feats, emb.encode(caps))
    again = fx.features(_frame(), _masks(_frame()))[1]
    assert again == caps  # seeded per (frame, mask)


def test_caption_confusion_and_unknown_objects():
    emb = HashEmbedder()
    noisy = build_feature_extractor("caption", categories={1: "bed", 2: "bathtub"}, embedder=emb,
                                    wrong_rate=1.0, attribute_rate=0.0)
    caps = {noisy.features(_frame(f"{i:06d}"), _masks(_frame()))[1][0] for i in range(10)}
    assert not caps & set(tagger_vocabulary().synonyms["bed"])  # always another class's name
    blind = build_feature_extractor("caption", categories={}, embedder=emb)
    assert blind.features(_frame(), _masks(_frame()))[1] == ["object", "object"]
    assert blind.n_unknown == 2
    feats, caps = blind.features(_frame(), [])
    assert feats.shape == (0, 8) and caps == []


def test_caption_with_the_bundled_sentence_encoder():
    torch.set_num_threads(1)
    fx = build_feature_extractor("caption", categories={1: "bed", 2: "bathtub"})
    feats, caps = fx.features(_frame(), _masks(_frame()))
    assert fx.name == "minilm-l6-v2" and feats.shape == (2, 384)


def test_mask_boxes():
    m = np.zeros((2, H, W), bool)
    m[0, 3:7, 10:12] = True
    assert mask_boxes(list(m)).tolist() == [[10, 3, 12, 7], [0, 0, 0, 0]]


@pytest.fixture(scope="module")
def tiny_clip(tmp_path_factory):
    """Tiny open_clip models of two widths (random weights saved to files)."""
    import open_clip

    d = tmp_path_factory.mktemp("clip")
    paths = {}
    for name, width in (("tiny-frames-clip", 32), ("tiny-frames-clip-wide", 48)):
        cfg = {"embed_dim": 16,
               "vision_cfg": {"image_size": 32, "layers": 1, "width": width, "head_width": 16,
                              "patch_size": 16},
               "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2,
                            "layers": 1}}
        (d / f"{name}.json").write_text(json.dumps(cfg))
        open_clip.add_model_config(d / f"{name}.json")
        torch.manual_seed(0)
        model = open_clip.create_model(name, pretrained=None)
        torch.save(model.state_dict(), d / f"{name}.pt")
        paths[name] = d / f"{name}.pt"
    return paths


def test_clip_features_of_mask_crops(tiny_clip):
    torch.set_num_threads(1)
    fx = build_feature_extractor("clip", weights=tiny_clip["tiny-frames-clip"],
                                 model_name="tiny-frames-clip", vocabulary=("bed", "bathtub", "sofa"))
    assert fx.name == "open_clip:tiny-frames-clip" and fx.dim == 16
    frame = _frame()
    frame.color[5:25, 30:50] = (200, 30, 30)
    feats, caps = fx.features(frame, _masks(frame))
    assert feats.shape == (2, 16) and set(caps) <= {"bed", "bathtub", "sofa"}
    np.testing.assert_allclose(np.linalg.norm(feats, axis=1), 1.0, atol=1e-5)
    assert not np.allclose(feats[0], feats[1])  # different crops, different features
    empty, none = fx.features(frame, [])
    assert empty.shape == (0, 16) and none == []


def test_clip_detectors_caption_background_so_it_drops(tiny_clip):
    from questmaps.config import ClipOptions
    from questmaps.synth.priors import object_classes

    cfg = DetectConfig(features="clip", clip=ClipOptions(weights=str(tiny_clip["tiny-frames-clip"]),
                                                         model_name="tiny-frames-clip"))
    _, fx = build_detectors(cfg)
    assert fx.vocabulary[:len(object_classes())] == tuple(object_classes())
    assert set(fx.vocabulary) >= {"wall", "floor", "ceiling"} and len(set(fx.vocabulary)) == len(fx.vocabulary)


def test_clip_refuses_bad_weights(tiny_clip, tmp_path):
    with pytest.raises(CheckpointError, match="cannot load as open_clip tiny-frames-clip"):
        build_feature_extractor("clip", weights=tiny_clip["tiny-frames-clip-wide"],
                                model_name="tiny-frames-clip")
    with pytest.raises(CheckpointError, match="not found"):
        build_feature_extractor("clip", weights=tmp_path / "none.pt",
                                model_name="tiny-frames-clip")
    with pytest.raises(CheckpointError, match="needs a weights file"):
        build_feature_extractor("clip", weights=None, model_name="tiny-frames-clip")
    with pytest.raises(InputError, match="unknown feature extractor"):
        build_feature_extractor("dino")


class ListMasks:
    name = "list"

    def __init__(self, masks):
        self._masks = masks

    def masks(self, frame):
        return self._masks


def _box_mask(y0, y1, x0, x1):
    m = np.zeros((H, W), bool)
    m[y0:y1, x0:x1] = True
    return m


def test_detect_frame_filters_as_conceptgraphs():
    frame = _frame()
    frame.depth_m[30:40, 0:10] = np.nan
    masks = [
        (_box_mask(5, 25, 5, 25), 0.9, 1),  # kept
        (_box_mask(0, 4, 0, 4), 0.9, 2),  # 16 px < 25: small
        (_box_mask(0, 40, 0, 40), 0.9, 3),  # box 2/3 of the image: background
        (_box_mask(5, 25, 30, 50), 0.1, 4),  # low confidence
        (_box_mask(30, 40, 0, 10), 0.9, 5),  # no depth under it
    ]
    stats = DetectStats()
    fx = build_feature_extractor("caption", categories={1: "bed"}, embedder=HashEmbedder())
    dets = detect_frame(frame, ListMasks(masks), fx, stats=stats, max_box_frac=0.5)
    assert [d.source_id for d in dets] == [1]
    d = dets[0]
    assert d.extra["box"] == (5, 5, 25, 25) and d.feature.shape == (8,) and d.caption
    assert stats.dropped == {"small": 1, "box_too_big": 1, "low_confidence": 1, "no_depth": 1}
    assert stats.masks == 5 and stats.kept == 1 and stats.frames == 1
    loose = detect_frame(frame, ListMasks(masks), fx, min_mask_px=1, max_box_frac=1.0,
                         min_confidence=0.0)
    assert [d.source_id for d in loose] == [1, 2, 3, 4]  # the no-depth mask stays out
    # by default the box filter is off: an object filmed from close by fills most of the image
    assert [d.source_id for d in detect_frame(frame, ListMasks(masks), fx)] == [1, 3]


class _Captions:
    """Fixed captions by source id, embedded by a hash embedder."""

    name, dim = "fixed", 8

    def __init__(self, captions):
        self.captions = captions

    def features(self, frame, masks):
        caps = [self.captions[src] for _, _, src in masks]
        return np.asarray(HashEmbedder().encode(caps), np.float32), caps


def test_detect_frame_drops_background_by_caption():
    frame = _frame()
    masks = [(_box_mask(5, 25, 5, 25), 0.9, 1), (_box_mask(0, 40, 0, 40), 0.9, 2),
             (_box_mask(30, 40, 30, 50), 0.9, 3), (_box_mask(5, 25, 30, 50), 0.9, 4)]
    fx = _Captions({1: "wardrobe", 2: "Wall", 3: "floor ", 4: "ceiling lamp"})
    stats = DetectStats()
    dets = detect_frame(frame, ListMasks(masks), fx, stats=stats)
    assert [d.caption for d in dets] == ["wardrobe", "ceiling lamp"]  # whole words only
    assert [d.source_id for d in dets] == [1, 4] and [d.extra["box"] for d in dets] == [(5, 5, 25, 25), (30, 5, 50, 25)]
    assert stats.dropped == {"background": 2} and stats.kept == 2
    assert len(detect_frame(frame, ListMasks(masks), fx, background=())) == 4


def test_detect_config_filters_are_checked():
    with pytest.raises(InputError, match="max_box_frac"):
        DetectConfig(max_box_frac=0.0)
    with pytest.raises(InputError, match="background"):
        DetectConfig(background=("wall", " "))
    assert DetectConfig().filter_kwargs() == {"min_mask_px": 25, "max_box_frac": 1.0, "min_confidence": 0.25,
                                              "background": ("wall", "floor", "ceiling")}


def test_detect_frame_empty_and_malformed():
    fx = build_feature_extractor("caption", categories={}, embedder=HashEmbedder())
    assert detect_frame(_frame(), ListMasks([]), fx) == []
    with pytest.raises(InputError, match="gave a mask of shape"):
        detect_frame(_frame(), ListMasks([(np.ones((3, 3), bool), 1.0, 1)]), fx)

    class Broken:
        name, dim = "broken", 8

        def features(self, frame, masks):
            return np.zeros((0, 8), np.float32), []

    with pytest.raises(InputError, match="gave 0 features for 1 masks"):
        detect_frame(_frame(), ListMasks([(_box_mask(5, 25, 5, 25), 1.0, 1)]), Broken())


def test_build_detectors_from_config():
    masks, fx = build_detectors(DetectConfig(), categories={1: "bed", 2: "bathtub"},
                                embedder=HashEmbedder())
    dets = detect_frame(_frame(), masks, fx)
    assert {d.source_id for d in dets} <= {1, 2} and dets
    with pytest.raises(CheckpointError, match="need a checkpoint"):
        build_detectors(DetectConfig(masks="sam"), embedder=HashEmbedder())
