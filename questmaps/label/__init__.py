"""Room labeling: object embeddings of a room -> a room label and a text-aligned room embedding.

``load_labeler(path).label_rooms([emb_room0, emb_room1, ...])`` is the map tool's entry;
``questmaps.label.train.train_labeler`` and ``questmaps.label.evaluate.evaluate_labeler`` are the
pipeline stages.

The names below are imported on first use, so importing a submodule (``questmaps.label.build``,
``questmaps.label.room_types``, the ONNX labeler) does not import torch.
"""

from __future__ import annotations

import importlib

_LAZY = {
    "UNKNOWN_LABEL": "questmaps.label.labeler",
    "LabelResult": "questmaps.label.labeler",
    "RoomLabeler": "questmaps.label.labeler",
    "VARIANTS": "questmaps.label.registry",
    "load_classifier": "questmaps.label.registry",
    "load_labeler": "questmaps.label.registry",
    "build_room_labeler": "questmaps.label.build",
}

__all__ = ["UNKNOWN_LABEL", "VARIANTS", "LabelResult", "RoomLabeler", "build_room_labeler", "load_classifier",
           "load_labeler"]


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value
    return value
