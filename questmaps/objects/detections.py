"""What one frame's mask generator + feature extractor hand to the 3D object fusion.

A ``Detection2D`` is one object mask in one posed RGB-D frame, with the feature that places it in
the embedding space of the map (an open_clip image crop or a sentence embedding of its caption).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Detection2D:
    """One mask in one frame.

    mask: bool (H, W) on the frame's colour/depth grid.
    confidence: in [0, 1] (the mask generator's score; 1.0 for user-given masks).
    feature: float32 (D,), unit-norm, in the space of the embedder that made it.
    caption: what the captioner / tagger calls it ("" when no captioner ran).
    source_id: the instance id the mask came from (render or user mask PNG), -1 if none.
    """

    mask: np.ndarray
    confidence: float
    feature: np.ndarray
    caption: str = ""
    source_id: int = -1
    extra: dict = field(default_factory=dict)
