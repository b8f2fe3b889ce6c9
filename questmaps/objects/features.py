"""Feature extractors: one frame's masks -> one unit feature and one caption per mask. The
registry ``build_feature_extractor(name, **kw)``:

- ``"caption"``: a caption per mask embedded by a text embedder (default: the bundled sentence
  encoder, ``build_text_embedder("minilm")``). For generated frames the caption is the category
  of the object the mask came from (``categories``: source id -> category) passed through the
  synthetic tagger's confusion (``questmaps.label.tagger``: synonyms, attributes, near misses,
  wrong captions), drawn per (seed, frame, mask). Masks of no known object are captioned
  ``unknown_caption`` and counted (``n_unknown``).
- ``"clip"``: open_clip's image tower over each mask's box crop padded by ``pad_px`` (20 px, as
  ConceptGraphs), model ``model_name`` (e.g. ViT-H-14, D = 1024) with a weights file the user
  supplies; the caption is the best match of the crop among ``vocabulary`` (the 34 object classes
  by default) under the same model's text tower.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from questmaps.config import CaptionOptions, ClipOptions
from questmaps.errors import InputError
from questmaps.io.frames import Frame
from questmaps.label import tagger
from questmaps.objects.masks import Mask
from questmaps.scene import ObjectGT

_C = CaptionOptions()
_P = ClipOptions()


@runtime_checkable
class FeatureExtractor(Protocol):
    """A frame and its masks -> float32 (k, D) unit rows and k captions.

    name: the embedding space (``"minilm-l6-v2"``, ``"open_clip:ViT-H-14"``); dim: D.
    """

    name: str
    dim: int

    def features(self, frame: Frame, masks: list[Mask]) -> tuple[np.ndarray, list[str]]:
        ...


def categories_of_objects(objects: list[ObjectGT]) -> dict[int, str]:
    """Instance id (object_id + 1, as in generated frames) -> category."""
    return {int(o.object_id) + 1: o.category for o in objects}


def mask_boxes(masks: list[np.ndarray]) -> np.ndarray:
    """int64 (k, 4) boxes [x0, y0, x1, y1) (exclusive ends) of bool (H, W) masks; empty -> zeros."""
    out = np.zeros((len(masks), 4), np.int64)
    for i, m in enumerate(masks):  # one pass per mask, over its row/column projections
        rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
        if len(rows):
            out[i] = cols[0], rows[0], cols[-1] + 1, rows[-1] + 1
    return out


@dataclass
class CaptionFeatureExtractor:
    """Captions (the tagger's confusion of each mask's object category) -> sentence embeddings."""

    categories: dict[int, str] = field(default_factory=dict)
    embedder: object | None = None
    seed: int = _C.seed
    wrong_rate: float = _C.wrong_rate
    near_miss_rate: float = _C.near_miss_rate
    attribute_rate: float = _C.attribute_rate
    unknown_caption: str = "object"
    n_unknown: int = 0
    runtime: str = "auto"  # where the sentence encoder runs when none is given (questmaps.runtime)

    def __post_init__(self) -> None:
        if self.embedder is None:
            from questmaps.embed import build_text_embedder

            self.embedder = build_text_embedder("minilm", runtime=self.runtime)
        self.name = self.embedder.name
        self.dim = int(self.embedder.dim)
        self.categories = {int(k): str(v) for k, v in self.categories.items()}

    def caption(self, frame_id: str, index: int, source_id: int) -> str:
        category = self.categories.get(int(source_id))
        if category is None:
            self.n_unknown += 1
            return self.unknown_caption
        rng = np.random.default_rng([self.seed, zlib.crc32(frame_id.encode()), index])
        tag = tagger.tag_objects([category], rng=rng, miss_rate=0.0, duplicate_rate=0.0,
                                 spurious_rate=0.0, wrong_rate=self.wrong_rate,
                                 near_miss_rate=self.near_miss_rate,
                                 attribute_rate=self.attribute_rate)
        return tag[0].caption

    def features(self, frame: Frame, masks: list[Mask]) -> tuple[np.ndarray, list[str]]:
        captions = [self.caption(frame.id, i, src) for i, (_, _, src) in enumerate(masks)]
        if not captions:
            return np.zeros((0, self.dim), np.float32), []
        return np.asarray(self.embedder.encode(captions), np.float32), captions


class ClipFeatureExtractor:
    """open_clip image features of each mask's padded box crop; captions by zero-shot match."""

    def __init__(self, *, weights: str | Path | None, model_name: str = _P.model_name,
                 pad_px: int = _P.pad_px, batch_size: int = 16, vocabulary: tuple[str, ...] | None = None,
                 model=None) -> None:
        from questmaps.embed.image import OpenClipImageEmbedder
        from questmaps.embed.text import OpenClipTextEmbedder, load_open_clip

        if pad_px < 0:
            raise InputError(f"clip features: pad_px must be >= 0, got {pad_px}")
        model = model if model is not None else load_open_clip(
            weights=None if weights is None else Path(weights), model_name=model_name)
        self._image = OpenClipImageEmbedder(weights=weights, model_name=model_name,
                                            batch_size=batch_size, model=model)
        text = OpenClipTextEmbedder(weights=weights, model_name=model_name, model=model)
        if vocabulary is None:
            from questmaps.synth.priors import object_classes

            vocabulary = object_classes()
        self.vocabulary = tuple(vocabulary)
        self._vocab_emb = text.encode([f"a photo of a {w}" for w in self.vocabulary])
        self.name = text.name
        self.dim = text.dim
        self.pad_px = int(pad_px)

    def features(self, frame: Frame, masks: list[Mask]) -> tuple[np.ndarray, list[str]]:
        if not masks:
            return np.zeros((0, self.dim), np.float32), []
        h, w = frame.color.shape[:2]
        boxes = mask_boxes([m for m, _, _ in masks])
        p = self.pad_px
        crops = [frame.color[max(y0 - p, 0):min(y1 + p, h), max(x0 - p, 0):min(x1 + p, w)]
                 for x0, y0, x1, y1 in boxes]
        vecs = self._image.encode(crops)
        best = np.argmax(vecs @ self._vocab_emb.T, axis=1) if len(self.vocabulary) else None
        captions = [self.vocabulary[i] for i in best] if best is not None else [""] * len(crops)
        return vecs.astype(np.float32), captions


FEATURE_EXTRACTORS = ("caption", "clip")


def build_feature_extractor(name: str, **kwargs) -> FeatureExtractor:
    """The feature extractor called ``name`` (``FEATURE_EXTRACTORS``) with its keyword arguments:
    caption (categories, embedder, seed, wrong_rate, near_miss_rate, attribute_rate,
    unknown_caption, runtime), clip (weights, model_name, pad_px, batch_size, vocabulary)."""
    try:
        if name == "caption":
            return CaptionFeatureExtractor(**kwargs)
        if name == "clip":
            return ClipFeatureExtractor(**kwargs)
    except TypeError as exc:
        raise InputError(f"feature extractor {name!r}: {exc}") from None
    raise InputError(f"unknown feature extractor {name!r} (choose {', '.join(FEATURE_EXTRACTORS)})")
