"""The viewer's JSON API (FastAPI TestClient) on bundles the tests write."""

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient
from map_fakes import WordEmbedder, corridor_bundle
from serve_fixtures import house_bundle

from questmaps.errors import BundleError, InputError
from questmaps.raster.grid import rasterize
from questmaps.serve import ServeParams, check_port, create_app
from questmaps.serve.catalog import CachedEmbedder
from questmaps.topomap import TopoMap, answer, write_bundle


@pytest.fixture()
def emb():
    return WordEmbedder()


@pytest.fixture()
def bundle_dir(tmp_path, emb):
    b = corridor_bundle(5, embedder=emb)
    rng = np.random.default_rng(0)
    b.points = rng.uniform([0, 0, 0], [16, 3, 2.6], (800, 3)).astype(np.float32)
    b.point_rooms = np.floor(b.points[:, 0] / 3.2).astype(np.int32)
    b.rasters = [rasterize(b.points, floor_z=0.0, ceiling_z=2.6)]
    return write_bundle(b, tmp_path / "corridor")


@pytest.fixture()
def client(bundle_dir, emb):
    return TestClient(create_app(bundle_dir, embedder=emb))


def test_map_payload(client):
    m = client.get("/api/map").json()
    assert m["scene_id"] == "corridor" and m["map_id"] == "corridor"
    assert [lv["index"] for lv in m["levels"]] == [0] and m["levels"][0]["bounds"][2] > 15
    assert [r["label"] for r in m["rooms"]] == ["kitchen", "bedroom", "bathroom", "kitchen",
                                                "bedroom"]
    r0 = m["rooms"][0]
    assert r0["geometry"]["type"] == "Polygon" and r0["area_m2"] == pytest.approx(9.0)
    assert r0["num_objects"] == 2 and r0["queryable"]
    assert len(m["doorways"]) == 4 and m["doorways"][0]["center"] == pytest.approx([3.1, 1.6])
    assert sorted((e["a"], e["b"]) for e in m["edges"]) == [(0, 1), (1, 2), (2, 3), (3, 4)]
    assert m["label_colors"]["kitchen"] != m["label_colors"]["bedroom"]
    assert len(m["similarity_scale"]) == 11 and m["has_cloud"]
    g = client.get("/api/graph").json()
    assert {n["kind"] for n in g["nodes"]} == {"level", "room", "object"}


def test_query_matches_the_cli_ranking(client, bundle_dir, emb):
    got = client.get("/api/query", params={"q": "where is the toilet", "top_k": 3})
    assert got.status_code == 200
    res = got.json()
    want = answer(TopoMap.load(bundle_dir, embedder=emb), "where is the toilet", top_k=3)
    assert [r["room_id"] for r in res["rooms"]] == [r["room_id"] for r in want["rooms"]]
    assert [r["score"] for r in res["rooms"]] == [r["score"] for r in want["rooms"]]
    assert res["rooms"][0]["label"] == "bathroom"
    assert res["rooms"][0]["objects"][0]["caption"] == "toilet"
    assert set(res["scores"]) == {"0", "1", "2", "3", "4"}
    best = str(res["rooms"][0]["room_id"])
    assert res["colors"][best] == "#fde725"  # viridis top: the heatmap PNGs' most similar colour
    assert "app;dur=" in got.headers["server-timing"]


def test_query_limits(client):
    long = client.get("/api/query", params={"q": "x" * 201})
    assert long.status_code == 422 and "at most 200 characters" in long.json()["detail"]
    assert client.get("/api/query", params={"q": "oven", "top_k": 51}).status_code == 422
    assert client.get("/api/query", params={"q": "oven", "top_k": 0}).status_code == 422
    assert client.get("/api/query", params={"q": "oven", "top_k": "many"}).status_code == 422
    blank = client.get("/api/query", params={"q": "   "})
    assert blank.status_code == 422 and "empty" in blank.json()["detail"]
    assert client.get("/api/query").status_code == 422
    tight = TestClient(create_app(client.app.state.catalog["corridor"].path,
                                  params=ServeParams(max_query_chars=5, max_top_k=2),
                                  embedder=WordEmbedder()))
    assert tight.get("/api/query", params={"q": "stove!"}).status_code == 422
    assert tight.get("/api/query", params={"q": "oven", "top_k": 3}).status_code == 422
    assert len(tight.get("/api/query", params={"q": "oven", "top_k": 2}).json()["rooms"]) == 2


def test_route_and_rooms(client):
    r = client.get("/api/route", params={"from": "0", "to": "bathroom"}).json()
    assert r["route"]["rooms"] == [0, 1, 2] and r["route"]["transitions"] == [0, 1]
    assert r["route"]["polyline"] == [[1.5, 1.5, 0], [3.1, 1.6, 0], [4.7, 1.5, 0], [6.3, 1.6, 0],
                                      [7.9, 1.5, 0]]
    bad = client.get("/api/route", params={"from": "0", "to": "attic"})
    assert bad.status_code == 422 and "no room is called 'attic'" in bad.json()["detail"]
    assert "/" not in bad.json()["detail"].split(":")[0]  # no absolute path in messages
    room = client.get("/api/rooms/2").json()
    assert room["label"] == "bathroom" and room["neighbours"] == [1, 3]
    assert sorted(o["caption"] for o in room["objects"]) == ["sink", "toilet"]
    assert client.get("/api/rooms/99").status_code == 404
    assert client.get("/api/rooms/abc").status_code == 422


def test_route_without_doorways(tmp_path, emb):
    b = corridor_bundle(3, embedder=emb)
    b.transitions = b.transitions[:1]
    c = TestClient(create_app(write_bundle(b, tmp_path / "b"), embedder=emb))
    r = c.get("/api/route", params={"from": 0, "to": 2}).json()
    assert r["route"] is None and "no route" in r["note"]


def test_cloud_is_binary_and_subsampled(bundle_dir, emb):
    c = TestClient(create_app(bundle_dir, params=ServeParams(cloud_max_points=300), embedder=emb))
    res = c.get("/api/cloud")
    n = int(res.headers["x-point-count"])
    assert res.headers["content-type"] == "application/octet-stream" and n == 300
    assert len(res.content) == 16 * n
    xyz = np.frombuffer(res.content[: 12 * n], "<f4").reshape(n, 3)
    rid = np.frombuffer(res.content[12 * n:], "<i4")
    np.testing.assert_array_equal(rid, np.floor(xyz[:, 0] / 3.2).astype(np.int32))


def test_bundle_without_cloud_or_embeddings(tmp_path, emb):
    b = corridor_bundle(2, embedder=emb)
    c = TestClient(create_app(write_bundle(b, tmp_path / "b"), embedder=emb))
    assert c.get("/api/cloud").status_code == 404 and not c.get("/api/map").json()["has_cloud"]
    for r in b.rooms:
        r.embedding = None
    c = TestClient(create_app(write_bundle(b, tmp_path / "e"), embedder=emb))
    assert not c.get("/api/map").json()["rooms"][0]["queryable"]
    res = c.get("/api/query", params={"q": "oven"})
    assert res.status_code == 409 and "no room has an embedding" in res.json()["detail"]


def test_page_and_docs_are_served_offline(client):
    page = client.get("/")
    assert page.status_code == 200 and "<svg id=\"plan\"" in page.text
    csp = page.headers["content-security-policy"]
    assert "default-src 'self'" in csp and "sha256-" in csp
    for path in ("/static/app.js", "/static/plan.js", "/static/common.js", "/static/view3d.js", "/static/style.css",
                 "/static/vendor/three.module.min.js", "/static/vendor/OrbitControls.js",
                 "/static/docs.js", "/docs"):
        res = client.get(path)
        assert res.status_code == 200, path
        assert "http://" not in res.text.replace("http://www.w3.org", "") or path.endswith(
            "three.module.min.js"), path  # nothing fetched from elsewhere
    spec = client.get("/openapi.json").json()
    assert {"/api/map", "/api/query", "/api/route", "/api/rooms/{room_id}", "/api/cloud",
            "/api/maps"} <= set(spec["paths"])
    q = {p["name"]: p for p in spec["paths"]["/api/query"]["get"]["parameters"]}
    assert q["q"]["schema"]["maxLength"] == 200 and q["top_k"]["schema"]["maximum"] == 50


@pytest.mark.parametrize(
    "url",
    [
        "/static/../bundle.json",
        "/static/%2e%2e/bundle.json",
        "/static/..%2f..%2fbundle.json",
        "/static/%2e%2e/%2e%2e/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
        "/static//etc/passwd",
        "/static/vendor/../../app.py",
        "/bundle.json",
        "/rooms.parquet",
        "/api/map?map=..",
        "/api/map?map=../corridor",
        "/api/map?map=%2Fetc%2Fpasswd",
        "/api/rooms/..%2F..%2Fbundle.json",
        "/api/cloud?map=points.npz",
    ],
)
def test_no_file_outside_is_readable(client, url):
    res = client.get(url)
    assert res.status_code in (400, 404, 422), (url, res.status_code)
    body = res.text
    assert "schema_version" not in body and "root:" not in body and "import " not in body


def test_several_maps(tmp_path, emb):
    write_bundle(corridor_bundle(3, embedder=emb), tmp_path / "maps" / "a house")
    write_bundle(house_bundle(emb), tmp_path / "maps" / "b")
    broken = tmp_path / "maps" / "c"
    broken.mkdir()
    (broken / "bundle.json").write_text("{not json")
    (tmp_path / "maps" / "notes").mkdir()  # a folder that is no bundle is not listed
    c = TestClient(create_app(tmp_path / "maps", embedder=emb))
    maps = c.get("/api/maps").json()
    assert [m["map_id"] for m in maps] == ["a-house", "b", "c"]
    assert maps[0]["ok"] and maps[1]["rooms"] == 7 and not maps[2]["ok"]
    assert maps[2]["error"].startswith("c/bundle.json: invalid JSON")
    assert c.get("/api/map").status_code == 400  # which one?
    assert c.get("/api/map", params={"map": "b"}).json()["scene_id"] == "house_demo"
    assert c.get("/api/map", params={"map": "c"}).status_code == 409
    assert c.get("/api/map", params={"map": "zzz"}).status_code == 404
    assert c.get("/api/query", params={"map": "a-house", "q": "pillow"}).json()["rooms"][0][
        "label"] == "bedroom"


def test_missing_and_malformed_bundles_fail_before_serving(tmp_path, emb):
    with pytest.raises(BundleError, match="no map bundle here"):
        create_app(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BundleError, match="neither a map bundle"):
        create_app(tmp_path / "empty")
    bad = write_bundle(corridor_bundle(2, embedder=emb), tmp_path / "bad")
    (bad / "rooms.parquet").write_bytes(b"not parquet")
    with pytest.raises(BundleError, match="rooms.parquet: not a readable Parquet"):
        create_app(bad)
    meta = json.loads((bad / "bundle.json").read_text())
    (bad / "bundle.json").write_text(json.dumps({**meta, "schema_version": "9.0"}))
    with pytest.raises(BundleError, match="schema version '9.0' is not supported"):
        create_app(bad)
    both = tmp_path / "both"
    for name in ("x", "y"):
        (both / name).mkdir(parents=True)
        (both / name / "bundle.json").write_text("[]")
    with pytest.raises(BundleError, match="no readable map bundle"):
        create_app(both)


def test_port_check(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(InputError, match=f"cannot listen on 127.0.0.1:{port}"):
            check_port("127.0.0.1", port)
    with pytest.raises(InputError, match="not in 1..65535"):
        check_port("127.0.0.1", 70000)


def test_cached_embedder_encodes_each_query_once(emb):
    c = CachedEmbedder(emb)
    a = c.encode(["oven"])
    calls = emb.calls
    np.testing.assert_array_equal(c.encode(["oven"]), a)
    assert emb.calls == calls and c.encode(["oven", "bed"]).shape == (2, 64)


def test_similarity_colours_are_the_heatmaps():
    from questmaps.serve.payload import similarity_hex
    from questmaps.viz.heatmap import similarity_colors

    rng = np.random.default_rng(1)
    scores = {int(i): float(v) for i, v in zip(rng.permutation(40), rng.uniform(-1, 1, 40))}
    ids = np.array(list(scores))
    want = [
        "#{:02x}{:02x}{:02x}".format(*(int(round(c * 255)) for c in rgb))
        for rgb in similarity_colors(scores, ids)
    ]
    assert [similarity_hex(scores)[i] for i in ids] == want
    assert similarity_hex({}) == {} and set(similarity_hex({3: 0.5}).values()) == {"#440154"}


def test_serve_refuses_before_listening(tmp_path, bundle_dir):
    import socket

    from questmaps.serve import serve

    with pytest.raises(BundleError, match="no map bundle here"):
        serve(tmp_path / "missing", port=1)
    b = corridor_bundle(2)
    for r in b.rooms:
        r.embedding = None
    b.embedder, b.embedding_dim = "", 0
    path = write_bundle(b, tmp_path / "plain")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        with pytest.raises(InputError, match="cannot listen"):
            serve(path, port=s.getsockname()[1])


def test_serve_runs_and_answers(tmp_path):
    """The real entry point in its own process: it listens on loopback and answers."""
    import subprocess
    import sys
    import time
    import urllib.request

    from serve_browser import free_port

    b = corridor_bundle(2)
    for r in b.rooms:
        r.embedding = None
    b.embedder, b.embedding_dim = "", 0
    path = write_bundle(b, tmp_path / "plain")
    port = free_port()
    code = f"from questmaps.serve import serve; serve({str(path)!r}, port={port})"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        deadline, body = time.monotonic() + 60, None
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/maps", timeout=2) as r:
                    body = json.loads(r.read())
                break
            except OSError:
                time.sleep(0.2)
        assert body is not None, proc.stdout.read() if proc.poll() is not None else "no answer"
        assert body[0]["map_id"] == "plain" and body[0]["queryable"] is False
    finally:
        proc.terminate()
        proc.wait(10)


def test_level_raster_png(client):
    import io

    from PIL import Image

    lv = client.get("/api/map").json()["levels"][0]["raster"]
    res = client.get("/api/levels/0/raster.png")
    assert res.status_code == 200 and res.headers["content-type"] == "image/png"
    img = np.asarray(Image.open(io.BytesIO(res.content)))
    assert img.shape[2] == 4 and img.shape[1] * lv["cell_m"] == pytest.approx(lv["width_m"])
    assert img.shape[0] * lv["cell_m"] == pytest.approx(lv["height_m"])
    assert (img[..., 3] == 255).any() and lv["x0"] <= 0.0 and lv["y0"] <= 0.0
    assert client.get("/api/levels/3/raster.png").status_code == 404


def test_only_named_hosts_are_answered(bundle_dir, emb):
    app = create_app(bundle_dir, embedder=emb, allowed_hosts=["127.0.0.1", "localhost"])
    ok = TestClient(app, base_url="http://127.0.0.1:8000")
    assert ok.get("/api/maps").status_code == 200
    assert ok.get("/api/maps", headers={"host": "localhost:8000"}).status_code == 200
    assert ok.get("/api/maps", headers={"host": "evil.example"}).status_code == 400


def test_label_colours_are_distinct_and_fixed():
    from questmaps.serve.payload import _room_types, label_colors

    types = _room_types()
    colors = label_colors(types + ["unlabeled"])
    assert len(types) == 23 and len({colors[t] for t in types}) == 23
    assert colors["unlabeled"] == "#bdbdbd" and label_colors(["kitchen"]) == {
        "kitchen": colors["kitchen"]}


def test_concurrent_queries_agree(client):
    from concurrent.futures import ThreadPoolExecutor

    texts = ["oven", "pillow", "toilet", "stove", "bed", "sink"] * 4

    def ask(t):
        return client.get("/api/query", params={"q": t, "top_k": 1}).json()["rooms"][0]["label"]

    with ThreadPoolExecutor(6) as pool:
        got = list(pool.map(ask, texts))
    want = {"oven": "kitchen", "stove": "kitchen", "pillow": "bedroom", "bed": "bedroom",
            "toilet": "bathroom", "sink": "bathroom"}
    assert got == [want[t] for t in texts]


def test_geometry_matches_shapely_geojson():
    from shapely.geometry import Polygon, box, mapping

    from questmaps.serve.payload import _geometries

    holed = Polygon([(0, 0), (4, 0), (4, 3), (0, 3)], [[(1, 1), (2, 1), (2, 2), (1, 2)]])
    polys = [box(0, 0, 1, 2), Polygon(), holed, box(5, 5, 6.0004, 7)]
    got = _geometries(polys)
    assert [len(g["coordinates"]) for g in got] == [1, 0, 2, 1]
    for g, p in zip(got, polys):
        for ring, want in zip(g["coordinates"], mapping(p).get("coordinates", [])):
            np.testing.assert_allclose(ring, want, atol=5e-4)
    assert got[3]["coordinates"][0][1][0] == 6.0 and _geometries([]) == []
