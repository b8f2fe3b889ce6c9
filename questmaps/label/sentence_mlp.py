"""Embedding-based baseline (paper Table II, after Chen et al. 2023): one sentence per room,
"a room containing X, Y and Z", embedded by a sentence encoder, then an MLP over the 23 types.

The paper embedded the sentence with RoBERTa; here the sentence encoder is the labeler's text
embedder (the bundled all-MiniLM-L6-v2 by default), since no other weights can be fetched. The
captions are listed once each, most frequent first (ties alphabetical), with counts above one
written as "3 x chair"; the encoder truncates long sentences at its maximum length (MiniLM: 256
word pieces), so in very crowded rooms the rarest captions fall off the end.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import torch
from torch import nn

from questmaps.embed.text import TextEmbedder
from questmaps.errors import CheckpointError, InputError
from questmaps.label.data import RoomObjects, labeled
from questmaps.label.fit import FitHistory, fit, minibatches
from questmaps.label.labeler import LabelResult, label_prior_from, result_from_probs
from questmaps.label.room_types import LABEL_INDEX, ROOM_LABELS


def room_sentence(captions: list[str] | tuple[str, ...]) -> str:
    """ "a room containing 2 x chair, table and lamp" (captions by count, then name)."""
    counts = Counter(" ".join(c.lower().split()) for c in captions)
    items = [f"{n} x {c}" if n > 1 else c for c, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))]
    if not items:
        return "an empty room"
    listed = items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]
    return f"a room containing {listed}"


class _MLP(nn.Module):
    def __init__(self, dim: int, hidden: int, dropout: float):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(dim, hidden), nn.ReLU(), nn.Dropout(dropout),
                                 nn.Linear(hidden, len(ROOM_LABELS)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class SentenceMLPLabeler:
    """Needs the text embedder at inference (``embedder``) to embed each room's sentence."""

    variant = "embedding"

    def __init__(self, *, mlp: _MLP, embedder: TextEmbedder | None, embedder_name: str, dim: int,
                 label_prior: np.ndarray, hidden: int, dropout: float, meta: dict | None = None):
        self.mlp = mlp.eval()
        self.embedder = embedder
        self.embedder_name, self.dim = embedder_name, int(dim)
        self.label_prior = np.asarray(label_prior, np.float64)
        self.hidden, self.dropout = hidden, dropout
        self.meta = dict(meta or {})

    @classmethod
    def fit(cls, train: list[RoomObjects], val: list[RoomObjects], *, embedder: TextEmbedder,
            hidden: int = 256, dropout: float = 0.2, epochs: int = 100, lr: float = 1e-3,
            batch_size: int = 128, seed: int = 0) -> tuple[SentenceMLPLabeler, FitHistory]:
        """Train the MLP on the sentence embeddings of the non-empty labeled training rooms."""
        tr = [r for r in labeled(train) if len(r)]
        va = [r for r in labeled(val) if len(r)]
        if not tr:
            raise InputError("no training rooms with objects and one of the 23 labels")
        x = torch.from_numpy(embedder.encode([room_sentence(r.captions) for r in tr]))
        y = torch.tensor([LABEL_INDEX[r.label] for r in tr])
        vx = torch.from_numpy(embedder.encode([room_sentence(r.captions) for r in va])) if va else None
        vy = torch.tensor([LABEL_INDEX[r.label] for r in va])
        torch.manual_seed(seed)
        mlp = _MLP(embedder.dim, hidden, dropout)
        hist = fit(
            mlp,
            batches=lambda rng: ((x[i], y[i]) for i in minibatches(len(tr), batch_size, rng)),
            loss_fn=lambda m, b: nn.functional.cross_entropy(m(b[0]), b[1]),
            val_accuracy=lambda m: float((m(vx).argmax(1) == vy).float().mean()) if vx is not None else 0.0,
            epochs=epochs, lr=lr, seed=seed, description="embedding-based baseline",
        )
        meta = {"epochs": epochs, "lr": lr, "seed": seed, "history": hist.to_dict(), "n_train_rooms": len(tr),
                "sentence_encoder": embedder.name}
        return cls(mlp=mlp, embedder=embedder, embedder_name=embedder.name, dim=embedder.dim,
                   label_prior=label_prior_from([r.label for r in labeled(train)]), hidden=hidden,
                   dropout=dropout, meta=meta), hist

    def predict_rooms(self, rooms: list[RoomObjects]) -> LabelResult:
        if self.embedder is None:
            raise CheckpointError("the embedding-based baseline needs its text embedder to predict")
        r = len(rooms)
        probs = np.zeros((r, len(ROOM_LABELS)))
        full = [i for i in range(r) if len(rooms[i])]
        if full:
            x = torch.from_numpy(self.embedder.encode([room_sentence(rooms[i].captions) for i in full]))
            with torch.no_grad():
                probs[full] = torch.softmax(self.mlp(x), 1).numpy()
        return result_from_probs(probs, rooms, full, self.label_prior)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {f"mlp.{k}": v for k, v in self.mlp.state_dict().items()} | {
            "label_prior": torch.from_numpy(self.label_prior)}

    def checkpoint_meta(self) -> dict:
        return dict(self.meta) | {"variant": self.variant, "embedder": self.embedder_name, "dim": self.dim,
                                  "hidden": self.hidden, "dropout": self.dropout}

    @classmethod
    def from_checkpoint(cls, meta: dict, state_dict: dict[str, torch.Tensor],
                        embedder: TextEmbedder | None = None) -> SentenceMLPLabeler:
        try:
            mlp = _MLP(int(meta["dim"]), int(meta["hidden"]), float(meta["dropout"]))
            mlp.load_state_dict({k[4:]: v for k, v in state_dict.items() if k.startswith("mlp.")})
            return cls(mlp=mlp, embedder=embedder, embedder_name=meta["embedder"], dim=int(meta["dim"]),
                       label_prior=state_dict["label_prior"].numpy(), hidden=int(meta["hidden"]),
                       dropout=float(meta["dropout"]), meta=meta)
        except (KeyError, RuntimeError) as exc:
            raise CheckpointError(f"embedding-based checkpoint does not load ({str(exc)[:160]})") from None
