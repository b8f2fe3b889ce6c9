"""GNN baseline (paper Table II, after Gulshan 2021): a room's objects as a graph, SAGEConv layers
(torch_geometric), per-object room logits averaged into the room's logits.

Nodes: the objects, features = their caption embeddings (D). Edges (both directions): every pair
of objects whose centroids are within ``radius`` metres, plus each object's nearest neighbour so
no object of a room with two or more is isolated. Two SAGEConv layers (mean aggregation, hidden
128, ReLU, dropout) and a linear layer give per-node logits; their mean over the room's nodes is
the room's logits (``global_mean_pool``).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import nn

from questmaps.errors import CheckpointError, InputError
from questmaps.label.data import RoomObjects, labeled
from questmaps.label.fit import FitHistory, fit, minibatches
from questmaps.label.labeler import LabelResult, label_prior_from, result_from_probs
from questmaps.label.room_types import LABEL_INDEX, ROOM_LABELS


def proximity_edges(centroids: np.ndarray, radius: float) -> np.ndarray:
    """int64 (2, E) directed edges between objects within ``radius`` m (+ nearest neighbours)."""
    k = len(centroids)
    if k < 2:
        return np.zeros((2, 0), np.int64)
    tree = cKDTree(centroids)
    pairs = set(map(tuple, tree.query_pairs(radius, output_type="ndarray").tolist()))
    _, nn_idx = tree.query(centroids, k=2)
    pairs |= {(min(i, j), max(i, j)) for i, j in enumerate(nn_idx[:, 1].tolist())}
    e = np.array(sorted(pairs), np.int64).T
    return np.concatenate([e, e[::-1]], axis=1)


class RoomGraphNet(nn.Module):
    def __init__(self, dim: int, hidden: int = 128, dropout: float = 0.2):
        super().__init__()
        from torch_geometric.nn import SAGEConv

        self.conv1 = SAGEConv(dim, hidden)
        self.conv2 = SAGEConv(hidden, hidden)
        self.drop = nn.Dropout(dropout)
        self.out = nn.Linear(hidden, len(ROOM_LABELS))

    def forward(self, x: torch.Tensor, edge_index: torch.Tensor, batch: torch.Tensor) -> torch.Tensor:
        from torch_geometric.nn import global_mean_pool

        h = self.drop(torch.relu(self.conv1(x, edge_index)))
        h = self.drop(torch.relu(self.conv2(h, edge_index)))
        return global_mean_pool(self.out(h), batch)


def _graph(room: RoomObjects, radius: float, y: int = -1):
    from torch_geometric.data import Data

    return Data(x=torch.from_numpy(np.asarray(room.embeddings, np.float32)),
                edge_index=torch.from_numpy(proximity_edges(room.centroids, radius)), y=torch.tensor([y]))


def _batch(graphs):
    from torch_geometric.data import Batch

    return Batch.from_data_list(graphs)


class GNNLabeler:
    variant = "gnn"

    def __init__(self, *, net: RoomGraphNet, embedder_name: str, dim: int, label_prior: np.ndarray,
                 radius: float, hidden: int, meta: dict | None = None):
        self.net = net.eval()
        self.embedder_name, self.dim = embedder_name, int(dim)
        self.label_prior = np.asarray(label_prior, np.float64)
        self.radius, self.hidden = float(radius), int(hidden)
        self.meta = dict(meta or {})

    @classmethod
    def fit(cls, train: list[RoomObjects], val: list[RoomObjects], *, embedder_name: str, radius: float = 2.0,
            hidden: int = 128, dropout: float = 0.2, epochs: int = 60, lr: float = 1e-3, batch_size: int = 64,
            seed: int = 0) -> tuple[GNNLabeler, FitHistory]:
        tr = [r for r in labeled(train) if len(r)]
        va = [r for r in labeled(val) if len(r)]
        if not tr:
            raise InputError("no training rooms with objects and one of the 23 labels")
        dim = tr[0].embeddings.shape[1]
        graphs = [_graph(r, radius, LABEL_INDEX[r.label]) for r in tr]
        val_batch = _batch([_graph(r, radius, LABEL_INDEX[r.label]) for r in va]) if va else None
        torch.manual_seed(seed)
        net = RoomGraphNet(dim, hidden, dropout)

        def loss_fn(m, b):
            return nn.functional.cross_entropy(m(b.x, b.edge_index, b.batch), b.y)

        def val_accuracy(m):
            if val_batch is None:
                return 0.0
            return float((m(val_batch.x, val_batch.edge_index, val_batch.batch).argmax(1) == val_batch.y).float().mean())

        hist = fit(net, batches=lambda rng: (_batch([graphs[i] for i in idx])
                                             for idx in minibatches(len(graphs), batch_size, rng)),
                   loss_fn=loss_fn, val_accuracy=val_accuracy, epochs=epochs, lr=lr, seed=seed,
                   description="GNN baseline")
        meta = {"epochs": epochs, "lr": lr, "seed": seed, "history": hist.to_dict(), "n_train_rooms": len(tr),
                "dropout": dropout}
        return cls(net=net, embedder_name=embedder_name, dim=dim, label_prior=label_prior_from(
            [r.label for r in labeled(train)]), radius=radius, hidden=hidden, meta=meta), hist

    def predict_rooms(self, rooms: list[RoomObjects]) -> LabelResult:
        r = len(rooms)
        probs = np.zeros((r, len(ROOM_LABELS)))
        full = [i for i in range(r) if len(rooms[i])]
        for i in full:
            if rooms[i].embeddings.shape[1] != self.dim:
                raise InputError(f"room {i}: object embeddings are {rooms[i].embeddings.shape[1]}-d, expected {self.dim}")
        for s in range(0, len(full), 256):
            chunk = full[s : s + 256]
            b = _batch([_graph(rooms[i], self.radius) for i in chunk])
            with torch.no_grad():
                probs[chunk] = torch.softmax(self.net(b.x, b.edge_index, b.batch), 1).numpy()
        return result_from_probs(probs, rooms, full, self.label_prior)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {f"net.{k}": v for k, v in self.net.state_dict().items()} | {
            "label_prior": torch.from_numpy(self.label_prior)}

    def checkpoint_meta(self) -> dict:
        return dict(self.meta) | {"variant": self.variant, "embedder": self.embedder_name, "dim": self.dim,
                                  "radius": self.radius, "hidden": self.hidden}

    @classmethod
    def from_checkpoint(cls, meta: dict, state_dict: dict[str, torch.Tensor]) -> GNNLabeler:
        try:
            net = RoomGraphNet(int(meta["dim"]), int(meta["hidden"]), float(meta.get("dropout", 0.2)))
            net.load_state_dict({k[4:]: v for k, v in state_dict.items() if k.startswith("net.")})
            return cls(net=net, embedder_name=meta["embedder"], dim=int(meta["dim"]),
                       label_prior=state_dict["label_prior"].numpy(), radius=float(meta["radius"]),
                       hidden=int(meta["hidden"]), meta=meta)
        except (KeyError, RuntimeError) as exc:
            raise CheckpointError(f"GNN checkpoint does not load ({str(exc)[:160]})") from None
