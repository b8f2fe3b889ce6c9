"""One posed RGB-D frame -> its object detections (masks filtered as ConceptGraphs does, then
features and captions for the masks kept).

Filters, in order: a mask under ``min_mask_px`` pixels, a mask whose box covers more than
``max_box_frac`` of the image (off by default), a confidence under ``min_confidence``, a mask
with fewer than ``min_mask_px`` pixels of valid depth (it cannot be lifted to 3D), and, once
captioned, a mask whose caption is a ``background`` word (wall, floor, ceiling).
``DetectStats`` counts what each filter dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from questmaps.config import DetectConfig
from questmaps.errors import InputError
from questmaps.io.frames import Frame
from questmaps.objects.detections import Detection2D
from questmaps.objects.features import FeatureExtractor, mask_boxes
from questmaps.objects.masks import MaskGenerator


@dataclass
class DetectStats:
    """What ``detect_frame`` saw and dropped, summed over the frames it is handed."""

    frames: int = 0
    masks: int = 0
    kept: int = 0
    dropped: dict[str, int] = field(default_factory=dict)

    def drop(self, reason: str, n: int) -> None:
        if n:
            self.dropped[reason] = self.dropped.get(reason, 0) + int(n)


def detect_frame(
    frame: Frame,
    mask_generator: MaskGenerator,
    feature_extractor: FeatureExtractor,
    *,
    min_mask_px: int = DetectConfig.min_mask_px,
    max_box_frac: float = DetectConfig.max_box_frac,
    min_confidence: float = DetectConfig.min_confidence,
    background: tuple[str, ...] | list[str] = DetectConfig.background,
    stats: DetectStats | None = None,
) -> list[Detection2D]:
    """The detections of one frame: masks from ``mask_generator`` that pass the filters, each
    with its unit feature and caption from ``feature_extractor``.

    Detection2D.extra holds ``box`` (x0, y0, x1, y1), exclusive ends, in pixels.
    Raises ``InputError`` when a generator returns a mask of another shape than the frame.
    """
    stats = DetectStats() if stats is None else stats
    stats.frames += 1
    raw = mask_generator.masks(frame)
    stats.masks += len(raw)
    if not raw:
        return []
    h, w = frame.depth_m.shape
    for m, _, _ in raw:
        if np.shape(m) != (h, w):
            raise InputError(f"frame {frame.id!r}: mask generator {mask_generator.name!r} gave a "
                             f"mask of shape {np.shape(m)}, the frame is {(h, w)}")
    masks = [np.asarray(m, bool) for m, _, _ in raw]
    conf = np.array([c for _, c, _ in raw], np.float64)
    area = np.array([m.sum() for m in masks], np.int64)
    boxes = mask_boxes(masks)
    box_frac = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1]) / float(h * w)
    valid = np.isfinite(frame.depth_m)
    depth_px = np.array([np.count_nonzero(m & valid) for m in masks], np.int64)
    small = area < min_mask_px
    big = ~small & (box_frac > max_box_frac)
    unsure = ~small & ~big & (conf < min_confidence)
    no_depth = ~small & ~big & ~unsure & (depth_px < min_mask_px)
    for reason, sel in (("small", small), ("box_too_big", big), ("low_confidence", unsure),
                        ("no_depth", no_depth)):
        stats.drop(reason, sel.sum())
    keep = np.flatnonzero(~(small | big | unsure | no_depth))
    if len(keep) == 0:
        return []
    kept = [raw[i] for i in keep]
    feats, captions = feature_extractor.features(frame, kept)
    if len(feats) != len(kept) or len(captions) != len(kept):
        raise InputError(f"feature extractor {feature_extractor.name!r} gave {len(feats)} "
                         f"features for {len(kept)} masks")
    bg = {w.strip().lower() for w in background}
    objects = [k for k, c in enumerate(captions) if str(c).strip().lower() not in bg]
    stats.drop("background", len(kept) - len(objects))
    stats.kept += len(objects)
    return [
        Detection2D(mask=masks[keep[k]], confidence=float(conf[keep[k]]), feature=feats[k],
                    caption=captions[k], source_id=int(raw[keep[k]][2]),
                    extra={"box": tuple(int(v) for v in boxes[keep[k]])})
        for k in objects
    ]
