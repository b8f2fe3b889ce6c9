"""Room and transition instance segmentation from the multi-channel raster.

``questmaps.segment.build.build_segmenter(config, name=...)`` builds any of them; the Mask R-CNN
lives in ``maskrcnn/``, the training-free one in ``geometric/``, the ground truth as a segmenter in
``gt``; ``align`` and ``tta`` wrap a network, ``hybrid`` combines one with the geometric segmenter;
``evaluate`` scores any of them. This package's own namespace holds only the records, so importing
one segmenter does not import the others.
"""

from questmaps.segment.types import RoomInstance, Segmentation, Segmenter, TransitionInstance

__all__ = ["RoomInstance", "Segmentation", "Segmenter", "TransitionInstance"]
