"""Room and transition instance segmentation from the multi-channel raster.

``build_segmenter(config, name=...)`` builds any of them (``questmaps.segment.build``); the
Mask R-CNN lives in ``maskrcnn/``, the training-free one in ``geometric/``, the ground truth as a
segmenter in ``gt``; ``align`` and ``tta`` wrap a network, ``hybrid`` combines one with the
geometric segmenter; ``evaluate`` scores any of them.
"""

from questmaps.segment.build import (
    EVALUATED,
    SEGMENTERS,
    build_evaluated_segmenter,
    build_segmenter,
    default_segmenter_checkpoint,
    describe,
)
from questmaps.segment.types import RoomInstance, Segmentation, Segmenter, TransitionInstance

__all__ = [
    "EVALUATED",
    "SEGMENTERS",
    "RoomInstance",
    "Segmentation",
    "Segmenter",
    "TransitionInstance",
    "build_evaluated_segmenter",
    "build_segmenter",
    "default_segmenter_checkpoint",
    "describe",
]
