"""Room labeling: object embeddings of a room -> a room label and a text-aligned room embedding.

``load_labeler(path).label_rooms([emb_room0, emb_room1, ...])`` is the map tool's entry;
``questmaps.label.train.train_labeler`` and ``questmaps.label.evaluate.evaluate_labeler`` are the
pipeline stages.
"""

from questmaps.label.labeler import UNKNOWN_LABEL, LabelResult, RoomLabeler
from questmaps.label.registry import VARIANTS, load_classifier, load_labeler

__all__ = ["UNKNOWN_LABEL", "VARIANTS", "LabelResult", "RoomLabeler", "load_classifier", "load_labeler"]
