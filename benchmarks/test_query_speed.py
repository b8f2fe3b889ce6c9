"""Query latency over a 1,000-room map once the sentence encoder is loaded (target p50 <= 10 ms).

Each round asks a query string never seen before, so the encoder's per-string cache cannot answer
it: the time is one MiniLM encoding plus one (1000, 384) x (384,) product and a top-k. A second
benchmark times the ranking alone (query embedding given), to show where the time goes.
"""

from __future__ import annotations

import itertools
import os

import numpy as np
import pandas as pd
import pytest
import torch
from shapely.geometry import box

from questmaps.objects.table import ObjectsTable
from questmaps.scene import Level
from questmaps.topomap.query import TopoMap
from questmaps.topomap.records import MapBundle, MapRoom

N_ROOMS = 1000


def _bundle(dim: int, name: str) -> MapBundle:
    rng = np.random.default_rng(0)
    emb = rng.normal(size=(N_ROOMS, dim)).astype(np.float32)
    emb /= np.linalg.norm(emb, axis=1, keepdims=True)
    rooms = [
        MapRoom(
            i,
            0,
            box(4 * (i % 40), 4 * (i // 40), 4 * (i % 40) + 3, 4 * (i // 40) + 3),
            "bedroom",
            0.9,
            emb[i],
            0.9,
            1,
        )
        for i in range(N_ROOMS)
    ]
    frame = pd.DataFrame(
        {
            "object_id": np.zeros(0, np.int32),
            "room_id": np.zeros(0, np.int32),
            "level": np.zeros(0, np.int16),
            "caption": [],
        }
    )
    objects = ObjectsTable(
        frame, np.zeros((0, 3), np.float32), np.zeros((0, dim), np.float32), name
    )
    return MapBundle(
        "bench", [Level(0, 0.0, 2.6)], rooms, [], objects, embedder=name, embedding_dim=dim
    )


@pytest.fixture(scope="module")
def topomap() -> TopoMap:
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    torch.set_num_threads(2)
    from questmaps.embed import build_text_embedder

    emb = build_text_embedder("minilm")
    tm = TopoMap(_bundle(emb.dim, emb.name), embedder=emb)
    tm.query("warm up the encoder")
    return tm


def test_query_1000_rooms(benchmark, topomap):
    counter = itertools.count()
    hits = benchmark.pedantic(
        lambda: topomap.query(f"a place to cook dinner number {next(counter)}", top_k=5),
        rounds=100,
        warmup_rounds=5,
    )
    assert len(hits) == 5 and hits[0].score >= hits[-1].score


def test_ranking_only_1000_rooms(benchmark, topomap):
    q = topomap.embed_query("a place to cook")

    def rank():
        s = topomap._room_matrix @ q
        top = np.argpartition(-s, 4)[:5]
        return top[np.argsort(-s[top])]

    top = benchmark.pedantic(rank, rounds=500, warmup_rounds=10)
    assert len(top) == 5
