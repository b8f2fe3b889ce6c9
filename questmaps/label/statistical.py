"""Statistical baseline (paper Table II, after Chen et al. 2023): the room label maximising the
product of object-given-room conditionals, estimated from co-occurrence counts of the training
split.

Objects are their captions (lower-cased, stripped): ``p(o | room) = (n(o, room) + 1) /
(sum_o' n(o', room) + V)``, with n the number of detections captioned o in training rooms of that
type and V the training vocabulary size (+1 smoothing). Scores are ``log prod_o p(o | room)`` over
the room's detections; as in the paper no label prior is multiplied in. Captions never seen in
training are skipped (no count to condition on). ``probs`` is the softmax of the log scores.
"""

from __future__ import annotations

import numpy as np
import torch

from questmaps.errors import CheckpointError, InputError
from questmaps.label.data import RoomObjects, labeled
from questmaps.label.labeler import LabelResult, empty_room_result, label_prior_from, softmax
from questmaps.label.room_types import LABEL_INDEX, ROOM_LABELS


def normalise_caption(caption: str) -> str:
    return " ".join(caption.lower().split())


class StatisticalLabeler:
    """vocabulary: V captions; log_cond: float (V, 23) log p(caption | room type)."""

    variant = "statistical"

    def __init__(self, *, vocabulary: list[str], log_cond: np.ndarray, label_prior: np.ndarray,
                 embedder_name: str = "", dim: int = 0, meta: dict | None = None):
        if log_cond.shape != (len(vocabulary), len(ROOM_LABELS)):
            raise CheckpointError(f"log_cond has shape {log_cond.shape}, expected ({len(vocabulary)}, 23)")
        self.vocabulary = list(vocabulary)
        self.index = {c: i for i, c in enumerate(self.vocabulary)}
        self.log_cond = np.asarray(log_cond, np.float64)
        self.label_prior = np.asarray(label_prior, np.float64)
        self.embedder_name, self.dim = embedder_name, dim
        self.meta = dict(meta or {})

    @classmethod
    def fit(cls, train: list[RoomObjects], *, embedder_name: str = "", dim: int = 0) -> StatisticalLabeler:
        """Count caption/room-type co-occurrences over the labeled rooms of ``train``."""
        rooms = labeled(train)
        if not rooms:
            raise InputError("no training rooms with one of the 23 labels")
        vocab = sorted({normalise_caption(c) for r in rooms for c in r.captions})
        index = {c: i for i, c in enumerate(vocab)}
        counts = np.zeros((len(vocab), len(ROOM_LABELS)))
        for r in rooms:
            for c in r.captions:
                counts[index[normalise_caption(c)], LABEL_INDEX[r.label]] += 1
        log_cond = np.log((counts + 1) / (counts.sum(0, keepdims=True) + len(vocab)))
        meta = {"n_train_rooms": len(rooms), "vocabulary_size": len(vocab)}
        return cls(vocabulary=vocab, log_cond=log_cond, label_prior=label_prior_from([r.label for r in rooms]),
                   embedder_name=embedder_name, dim=dim, meta=meta)

    def predict_rooms(self, rooms: list[RoomObjects]) -> LabelResult:
        r = len(rooms)
        probs = np.zeros((r, len(ROOM_LABELS)))
        labels, scores, notes = [], np.zeros(r, np.float32), []
        for i, room in enumerate(rooms):
            idx = [self.index[c] for c in map(normalise_caption, room.captions) if c in self.index]
            if not idx:
                label, score, probs[i], note = empty_room_result(room.area_m2, self.label_prior)
                if len(room):
                    note = "no known captions: " + note.split(": ", 1)[1]
            else:
                probs[i] = softmax(self.log_cond[idx].sum(0))
                c = int(np.argmax(probs[i]))
                label, score, note = ROOM_LABELS[c], probs[i, c], ""
            labels.append(label)
            scores[i] = score
            notes.append(note)
        return LabelResult(labels, scores, np.zeros((r, 0), np.float32), probs.astype(np.float32), notes)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"log_cond": torch.from_numpy(self.log_cond), "label_prior": torch.from_numpy(self.label_prior)}

    def checkpoint_meta(self) -> dict:
        return dict(self.meta) | {"variant": self.variant, "embedder": self.embedder_name, "dim": self.dim,
                                  "vocabulary": self.vocabulary}

    @classmethod
    def from_checkpoint(cls, meta: dict, state_dict: dict[str, torch.Tensor]) -> StatisticalLabeler:
        try:
            return cls(vocabulary=meta["vocabulary"], log_cond=state_dict["log_cond"].numpy(),
                       label_prior=state_dict["label_prior"].numpy(), embedder_name=meta["embedder"],
                       dim=int(meta["dim"]), meta=meta)
        except KeyError as exc:
            raise CheckpointError(f"statistical checkpoint lacks {exc}") from None
