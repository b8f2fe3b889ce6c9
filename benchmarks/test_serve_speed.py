"""The viewer's speed: server-side query time (Server-Timing header) on the demo-like house
(target <= 50 ms) and on a 1,000-room map, and, in headless chromium, time to interactive, to
draw the 1,000-room plan, to zoom it and to answer a query on it. Numbers go to extra_info.

Queries are strings never asked before, so the encoder's cache cannot answer them.
"""

from __future__ import annotations

import itertools
import os
import statistics
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from serve_browser import browser_missing, chromium_page, live_server  # noqa: E402
from serve_fixtures import grid_bundle, house_bundle  # noqa: E402

N_ROOMS = 1000


@pytest.fixture(scope="module")
def maps(tmp_path_factory):
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import torch

    from questmaps.embed import build_text_embedder
    from questmaps.topomap import write_bundle

    torch.set_num_threads(2)
    emb = build_text_embedder("minilm")
    root = tmp_path_factory.mktemp("serve_bench")
    write_bundle(house_bundle(emb), root / "house")
    write_bundle(grid_bundle(N_ROOMS, emb), root / "grid")
    return root


@pytest.fixture(scope="module")
def client(maps):
    from fastapi.testclient import TestClient

    from questmaps.serve import create_app

    c = TestClient(create_app(maps))
    for m in ("house", "grid"):
        c.get("/api/query", params={"map": m, "q": "warm up the encoder"})
        c.get("/api/map", params={"map": m})
    return c


def _server_ms(response) -> float:
    return float(response.headers["server-timing"].split("dur=")[1])


def _query_bench(benchmark, client, map_id: str) -> float:
    counter = itertools.count()
    server, encode = [], []
    embedder = client.app.state.catalog[map_id].topomap.embedder

    def ask():
        i = next(counter)
        r = client.get("/api/query", params={"map": map_id, "q": f"{map_id}: a place to cook {i}",
                                             "top_k": 5})
        assert r.status_code == 200
        server.append(_server_ms(r))
        t0 = time.perf_counter()  # the encoder's share: one more never-seen string
        embedder.encode([f"{map_id}: somewhere to sleep {i}"])
        encode.append(1000 * (time.perf_counter() - t0))
        return r.json()

    out = benchmark.pedantic(ask, rounds=40, warmup_rounds=3)
    p50 = statistics.median(server)
    benchmark.extra_info.update(server_p50_ms=round(p50, 2),
                                server_p90_ms=round(sorted(server)[int(0.9 * len(server))], 2),
                                encode_p50_ms=round(statistics.median(encode), 2),
                                load_average=round(os.getloadavg()[0], 2))
    assert len(out["rooms"]) == 5
    return p50


def test_query_house(benchmark, client):
    p50 = _query_bench(benchmark, client, "house")
    assert p50 <= 50.0, f"server-side query p50 {p50:.1f} ms"


def test_query_1000_rooms(benchmark, client):
    p50 = _query_bench(benchmark, client, "grid")
    assert p50 <= 100.0, f"server-side query p50 {p50:.1f} ms on {N_ROOMS} rooms"


def test_map_payload_1000_rooms(benchmark, client, maps):
    from fastapi.testclient import TestClient

    from questmaps.serve import create_app

    def first_map():  # a fresh app: the payload is built, not taken from the per-map cache
        return TestClient(create_app(maps / "grid")).get("/api/map")

    r = benchmark.pedantic(first_map, rounds=3)
    benchmark.extra_info.update(map_json_kb=round(len(r.content) / 1024))
    assert len(r.json()["rooms"]) == N_ROOMS


@pytest.mark.skipif(browser_missing() is not None, reason=str(browser_missing()))
def test_browser_1000_rooms(benchmark, maps):
    from questmaps.serve import create_app

    app = create_app(maps)
    with live_server(app) as url, chromium_page() as (page, problems):
        timings = {}

        def load(map_id):
            page.goto(f"{url}/?map={map_id}")
            page.wait_for_selector("body[data-ready='1'] #rooms-layer path.room")
            return page.evaluate("window.__qm.timings.ready_ms")

        timings["house_ready_ms"] = load("house")
        timings["grid_ready_ms"] = benchmark.pedantic(lambda: load("grid"), rounds=3)
        assert page.locator("#rooms-layer path.room").count() == N_ROOMS
        timings["grid_draw_ms"] = statistics.median(
            page.evaluate("window.__qm.redraw()") for _ in range(5))
        timings["grid_zoom_ms"] = statistics.median(
            page.evaluate("window.__qm.zoom(0.8)") for _ in range(5))
        timings["grid_query_ms"] = statistics.median(
            page.evaluate(f"window.__qm.ask('somewhere to sleep {i}')") for i in range(5))
        benchmark.extra_info.update({k: round(v, 1) for k, v in timings.items()})
        benchmark.extra_info["load_average"] = round(os.getloadavg()[0], 2)
        print(timings)
        assert problems == []
        assert timings["house_ready_ms"] < 1000
        assert timings["grid_draw_ms"] < 1000 and timings["grid_query_ms"] < 1000
