"""The segmenter extension point: a name from params.yaml -> an object with ``segment(raster)``.

``maskrcnn`` needs ``checkpoint`` (a file from ``train_segmenter``; ``tta``: params.yaml
``segmenter.tta``, test-time augmentation when its ``enabled`` is true; ``align``: params.yaml
``segmenter.align``, each level turned onto its walls' axes when its ``enabled`` is true; other
kwargs go to ``load_segmenter``); ``geometric`` takes ``GeometricSegmenter``'s parameters (no training);
``hybrid`` is the Mask R-CNN with geometric fill-in (``questmaps.segment.hybrid``): ``checkpoint``
plus ``HybridSegmenter``'s parameters, and ``geometric`` (a dict of the geometric ones).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

from questmaps.errors import InputError
from questmaps.raster import Raster
from questmaps.segment.types import Segmentation

SEGMENTERS = ("maskrcnn", "geometric", "hybrid")


class Segmenter(Protocol):
    def segment(self, raster: Raster) -> Segmentation: ...


def build_segmenter(name: str, **kwargs: Any) -> Segmenter:
    """A segmenter by name: ``"maskrcnn"`` (``checkpoint=...``) or ``"geometric"``."""
    if name == "maskrcnn":
        from questmaps.segment.checkpoint import TRAIN_HINT
        from questmaps.segment.predict import load_segmenter

        checkpoint = kwargs.pop("checkpoint", None)
        tta = dict(kwargs.pop("tta", None) or {})
        align = dict(kwargs.pop("align", None) or {})
        if checkpoint is None:
            raise InputError("the maskrcnn segmenter needs checkpoint=<file>; "
                             + TRAIN_HINT.format(path="models/segmenter-compact-multi.pt"))
        seg = load_segmenter(Path(checkpoint), **kwargs)
        if tta.get("enabled"):
            from questmaps.segment.tta import TTASegmenter

            seg = TTASegmenter.from_params(seg, tta)
        if align.get("enabled"):
            from questmaps.segment.align import AlignedSegmenter

            return AlignedSegmenter.from_params(seg, align)
        return seg
    if name == "geometric":
        from questmaps.segment.geometric import GeometricSegmenter

        return GeometricSegmenter(**kwargs)
    if name == "hybrid":
        from questmaps.segment.geometric import GeometricSegmenter
        from questmaps.segment.hybrid import HybridSegmenter

        geometric = GeometricSegmenter.from_params(dict(kwargs.pop("geometric", None) or {}))
        checkpoint = kwargs.pop("checkpoint", None)
        score_threshold = kwargs.pop("score_threshold", 0.5)
        tta = kwargs.pop("tta", None)
        align = kwargs.pop("align", None)
        return HybridSegmenter(build_segmenter("maskrcnn", checkpoint=checkpoint, score_threshold=score_threshold,
                                               tta=tta, align=align), geometric, **kwargs)
    raise InputError(f"unknown segmenter {name!r} (known: {', '.join(SEGMENTERS)})")
