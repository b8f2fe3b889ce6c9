"""Small fixtures for the room-labeling tests: a fast deterministic text embedder and tiny
room sets whose labels follow from their objects."""

from __future__ import annotations

import hashlib

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from shapely.geometry import box

from questmaps.io.scene_folder import write_scene
from questmaps.label.data import RoomObjects
from questmaps.scene import Level, ObjectGT, RoomGT, Scene


class HashEmbedder:
    """A TextEmbedder stand-in: each word maps to a fixed random unit vector (seeded by its hash);
    a text is the normalised sum of its words, so texts sharing words are similar."""

    def __init__(self, dim: int = 48, name: str = "hash-test"):
        self.dim, self.name = dim, name
        self.calls = 0

    def _word(self, w: str) -> np.ndarray:
        seed = int.from_bytes(hashlib.sha256(w.encode()).digest()[:8], "little")
        return np.random.default_rng(seed).normal(size=self.dim)

    def encode(self, texts: list[str]) -> np.ndarray:
        self.calls += 1
        out = np.zeros((len(texts), self.dim), np.float32)
        for i, t in enumerate(texts):
            v = sum((self._word(w) for w in t.lower().replace(",", " ").split()), np.zeros(self.dim))
            out[i] = v / max(np.linalg.norm(v), 1e-12)
        return out


# Distinctive objects per room type (a clean toy world).
TOY_OBJECTS = {
    "bedroom": ["bed", "nightstand", "wardrobe", "lamp"],
    "kitchen": ["refrigerator", "oven", "kitchen sink", "microwave"],
    "bathroom": ["toilet", "bathtub", "bathroom sink", "towel"],
    "office": ["desk", "office chair", "computer monitor", "printer"],
}


def toy_rooms(n: int, embedder, *, seed: int, labels=tuple(TOY_OBJECTS)) -> list[RoomObjects]:
    """n rooms, each with 2-4 of its type's objects (+ a shared 'picture' half the time)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        label = labels[i % len(labels)]
        k = int(rng.integers(2, 5))
        caps = list(rng.choice(TOY_OBJECTS[label], size=k, replace=False))
        if rng.random() < 0.5:
            caps.append("picture")
        cents = rng.uniform(0, 4, (len(caps), 3)).astype(np.float32)
        out.append(RoomObjects(f"toy/{i}", label, tuple(caps), embedder.encode(caps), cents, 12.0))
    return out


def write_toy_dataset(root, *, n_scenes: int = 6, seed: int = 0) -> None:
    """Scene folders (two furnished-by-hand rooms each) + scenes.parquet with a split column."""
    rng = np.random.default_rng(seed)
    splits = ["train", "train", "train", "val", "test", "test"][:n_scenes]
    labels = list(TOY_OBJECTS)
    rows = []
    for s, split in enumerate(splits):
        rooms, objects = [], []
        for r in range(2):
            label = labels[(s + r) % len(labels)]
            rooms.append(RoomGT(r, 0, label, box(r * 5.0, 0, r * 5.0 + 4, 3)))
            for cat in TOY_OBJECTS[label][: 2 + r]:
                c = np.array([r * 5.0 + rng.uniform(0.5, 3.5), rng.uniform(0.5, 2.5), 0.5])
                objects.append(ObjectGT(len(objects), r, 0, cat, c, np.eye(3), np.full(3, 0.3)))
        rooms.append(RoomGT(2, 0, "hallway", box(10, 0, 12, 1.2)))  # no objects
        sid = f"toy_{s:03d}"
        write_scene(Scene(sid, np.zeros((0, 3), np.float32), levels=[Level(0, 0.0, 2.6)], rooms=rooms,
                          objects=objects, meta={"split": split}), root / sid)
        rows.append({"scene_id": sid, "split": split})
    pq.write_table(pa.Table.from_pylist(rows), root / "scenes.parquet")
