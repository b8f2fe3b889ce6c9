"""The room encoder (paper Method B.3): a transformer over [CLS; f_o1; f_o2; ...].

Object embeddings (D, from the text/image embedder) are the tokens, with no positional encoding:
a room's objects are a set. A learned CLS token is prepended; padding is masked. The CLS output,
projected by one linear layer, is e_CLS in the embedder's space (D wide), so it can be compared
with room-phrase and query embeddings by cosine. The ``logits`` variant adds a linear head on
e_CLS (paper: "a simple single-layer perceptron").
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from questmaps.errors import InputError
from questmaps.label.pooling import pad_rooms, pool_objects

__all__ = ["PROFILES", "EncoderConfig", "RoomEncoder", "collate", "contrastive_loss", "pool_objects"]


@dataclass(frozen=True)
class EncoderConfig:
    """Transformer size. ``paper``: D=1024 with ViT-H-14, 8 heads, 8 layers, dropout 0.2."""

    dim: int
    layers: int = 8
    heads: int = 8
    ff_mult: int = 2
    dropout: float = 0.2
    n_classes: int = 23
    logits_head: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


PROFILES: dict[str, dict] = {
    # layers/heads/dropout from the paper; epochs and lr from its Training Details.
    "paper": {"layers": 8, "heads": 8, "ff_mult": 2, "dropout": 0.2, "epochs": 400, "lr": 1e-5},
    # small enough to train on 2 CPU threads in minutes; D is kept so e_CLS stays in text space.
    "compact": {"layers": 2, "heads": 8, "ff_mult": 2, "dropout": 0.2, "epochs": 15, "lr": 3e-4},
}


class RoomEncoder(nn.Module):
    """x: float (B, K, D) object embeddings, valid: bool (B, K) (True = a real object).

    ``forward`` returns e_CLS float (B, D), not normalised; with ``logits_head`` also (B, 23) logits.
    A room with K = 0 still gets an output (the CLS token attends to itself only), but callers
    use the documented empty-room fallback instead.
    """

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        if cfg.dim % cfg.heads:
            raise InputError(f"model size {cfg.dim} is not divisible by {cfg.heads} heads")
        self.cfg = cfg
        self.cls = nn.Parameter(torch.randn(cfg.dim) * 0.02)
        layer = nn.TransformerEncoderLayer(
            d_model=cfg.dim, nhead=cfg.heads, dim_feedforward=cfg.ff_mult * cfg.dim,
            dropout=cfg.dropout, batch_first=True, norm_first=True,
        )
        self.encoder = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(cfg.dim)
        self.proj = nn.Linear(cfg.dim, cfg.dim)
        self.head = nn.Linear(cfg.dim, cfg.n_classes) if cfg.logits_head else None

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        b = x.shape[0]
        tokens = torch.cat([self.cls.expand(b, 1, -1), x], dim=1)
        pad = torch.cat([torch.zeros(b, 1, dtype=torch.bool, device=x.device), ~valid], dim=1)
        h = self.encoder(tokens, src_key_padding_mask=pad)
        e = self.proj(self.norm(h[:, 0]))
        return e, (self.head(e) if self.head is not None else None)


def collate(rooms: list[np.ndarray], dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Pad a list of (k_i, D) arrays to float (B, K_max, D) + valid mask bool (B, K_max) tensors
    (``pooling.pad_rooms``). K_max is at least 1 so an all-empty batch still has a shape."""
    x, valid = pad_rooms(rooms, dim)
    return torch.from_numpy(x), torch.from_numpy(valid)


def contrastive_loss(e: torch.Tensor, phrases: torch.Tensor, target: torch.Tensor, tau: float) -> torch.Tensor:
    """The paper's NT-Xent-like loss: -log softmax_j(sim(e, t_j) / tau)[pos], sim = cosine.

    e: (B, D) e_CLS; phrases: (C, D) unit room-phrase embeddings; target: long (B,) class index.
    """
    sim = nn.functional.normalize(e, dim=1) @ phrases.T
    return nn.functional.cross_entropy(sim / tau, target)
