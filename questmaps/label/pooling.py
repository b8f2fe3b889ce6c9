"""A room's object tokens for the room encoder, in numpy (no torch): pooling a crowded room and
padding a batch of rooms. ``questmaps.label.model`` (torch) and the ONNX labeler both use them."""

from __future__ import annotations

import numpy as np


def pool_objects(emb: np.ndarray, max_objects: int, *, seed: int = 0) -> np.ndarray:
    """At most ``max_objects`` tokens for a room: unchanged when k <= max_objects; otherwise the
    k embeddings are clustered (k-means, ``max_objects`` clusters) and each cluster is one token,
    its normalised mean. Pooling, not truncation, so no object is ignored in a crowded room."""
    if len(emb) <= max_objects:
        return emb
    from sklearn.cluster import KMeans

    km = KMeans(n_clusters=max_objects, n_init=1, random_state=seed).fit(emb)
    centers = np.stack([emb[km.labels_ == c].mean(0) for c in range(max_objects)])
    return (centers / np.maximum(np.linalg.norm(centers, axis=1, keepdims=True), 1e-12)).astype(np.float32)


def pad_rooms(rooms: list[np.ndarray], dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Pad a list of (k_i, D) arrays to float32 (B, K_max, D) + valid mask bool (B, K_max).
    K_max is at least 1 so an all-empty batch still has a shape."""
    kmax = max([len(r) for r in rooms] + [1])
    x = np.zeros((len(rooms), kmax, dim), np.float32)
    valid = np.zeros((len(rooms), kmax), bool)
    for i, r in enumerate(rooms):
        x[i, : len(r)] = r
        valid[i, : len(r)] = True
    return x, valid
