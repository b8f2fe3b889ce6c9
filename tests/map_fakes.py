"""Small stand-ins for the trained models, for the map/bundle/query tests.

``WordEmbedder`` embeds text as a hashed bag of words (so "kitchen stove" and "the stove" share a
direction); ``MeanLabeler`` labels a room with the room type whose name is closest to the mean of
its object embeddings. Both are deterministic and need no weights.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import dataclass

import numpy as np
import pandas as pd
from shapely.geometry import box

from questmaps.objects.table import ObjectsTable
from questmaps.scene import Level
from questmaps.topomap.records import MapBundle, MapRoom, MapTransition

ROOM_WORDS = {
    "kitchen": "kitchen stove oven fridge cook",
    "bedroom": "bedroom bed pillow sleep",
    "bathroom": "bathroom toilet sink shower wash",
}


VOCAB = sorted({w for words in ROOM_WORDS.values() for w in words.split()})


class WordEmbedder:
    """Bag of words, dim 64, unit rows: the words of ``ROOM_WORDS`` get their own axes, other words
    share the remaining axes by hash; ``calls`` counts encode() calls."""

    def __init__(self, dim: int = 64, name: str = "fake-words") -> None:
        self.dim, self.name, self.calls = dim, name, 0
        self.index = {w: i for i, w in enumerate(VOCAB)}

    def encode(self, texts: list[str]) -> np.ndarray:
        self.calls += 1
        out = np.zeros((len(texts), self.dim), np.float32)
        for i, t in enumerate(texts):
            for w in re.findall(r"[a-z]{3,}", t.lower()):  # short words (a, the) carry nothing
                j = self.index.get(w, len(VOCAB) + zlib.crc32(w.encode()) % (self.dim - len(VOCAB)))
                out[i, j] += 1.0
        n = np.linalg.norm(out, axis=1, keepdims=True)
        return out / np.maximum(n, 1e-12)


@dataclass
class LabelResult:
    labels: list[str]
    scores: np.ndarray
    embeddings: np.ndarray
    probs: np.ndarray
    notes: list[str]


class MeanLabeler:
    def __init__(self, embedder: WordEmbedder) -> None:
        self.embedder = embedder
        self.embedder_name, self.dim = embedder.name, embedder.dim
        self.names = list(ROOM_WORDS)
        self.protos = embedder.encode([ROOM_WORDS[n] for n in self.names])

    def label_rooms(self, rooms: list[np.ndarray], *, areas_m2=None) -> LabelResult:
        """Empty rooms: label "hallway", score 0.1, zero embedding (as the real one's prior)."""
        emb = np.zeros((len(rooms), self.dim), np.float32)
        for i, r in enumerate(rooms):
            if len(r):
                emb[i] = r.mean(0) / max(np.linalg.norm(r.mean(0)), 1e-12)
        sims = emb @ self.protos.T
        best = sims.argmax(1)
        labels = [self.names[b] if len(r) else "hallway" for b, r in zip(best, rooms)]
        scores = np.where([len(r) > 0 for r in rooms], sims.max(1), 0.1).astype(np.float32)
        return LabelResult(labels, scores, emb, sims, [])


def objects_table(centroids, captions, embedder: WordEmbedder) -> ObjectsTable:
    n = len(captions)
    frame = pd.DataFrame(
        {
            "object_id": np.arange(n, dtype=np.int32),
            "room_id": np.full(n, -1, np.int32),
            "level": np.zeros(n, np.int16),
            "caption": list(captions),
        }
    )
    emb = embedder.encode(list(captions)) if n else np.zeros((0, embedder.dim), np.float32)
    return ObjectsTable(frame, np.asarray(centroids, np.float32).reshape(-1, 3), emb, embedder.name)


def corridor_bundle(n_rooms: int = 4, *, embedder: WordEmbedder | None = None) -> MapBundle:
    """``n_rooms`` 3x3 m rooms in a row along x, each joined to the next by a doorway; rooms cycle
    through kitchen, bedroom, bathroom, with two matching objects each."""
    embedder = embedder or WordEmbedder()
    names = list(ROOM_WORDS)
    rooms, doors, cents, caps = [], [], [], []
    for i in range(n_rooms):
        label = names[i % 3]
        words = ROOM_WORDS[label].split()
        poly = box(3.2 * i, 0, 3.2 * i + 3, 3)
        cap = [words[1], words[2]]
        cents += [(3.2 * i + 1, 1, 0.5), (3.2 * i + 2, 2, 0.5)]
        caps += cap
        e = embedder.encode([" ".join(cap)])[0]
        rooms.append(MapRoom(i, 0, poly, label, 0.9, e, 0.95, 2))
        if i:
            doors.append(
                MapTransition(i - 1, 0, box(3.2 * i - 0.2, 1.2, 3.2 * i, 2.0), i - 1, i, 0.9)
            )
    objs = objects_table(cents, caps, embedder)
    objs.frame["room_id"] = np.repeat(np.arange(n_rooms), 2).astype(np.int32)
    return MapBundle(
        scene_id="corridor",
        levels=[Level(0, 0.0, 2.6)],
        rooms=rooms,
        transitions=doors,
        objects=objs,
        embedder=embedder.name,
        embedding_dim=embedder.dim,
        meta={"segmenter": "test", "notes": []},
    )
