"""The viewer's web app: a JSON API over one or several map bundles, and the page on top of it.

Routes (``map`` names one map of ``/api/maps``; it may be left out when there is only one)::

    GET /                    the page (static/index.html)
    GET /docs                an offline API page built from /openapi.json
    GET /api/maps            the maps served (id, scene, counts, or the error that broke one)
    GET /api/map             levels, rooms (labels, areas, GeoJSON polygons), doorways, room graph
    GET /api/graph           the bundle's whole graph (networkx node-link JSON)
    GET /api/query?q=&top_k= rooms ranked as `questmaps query` ranks them, with their objects
    GET /api/route?from=&to= the route through doorways (room ids or labels) and a line to draw
    GET /api/rooms/{id}      one room and its objects
    GET /api/cloud           the stored cloud, subsampled: float32 xyz then int32 room ids

Only the packaged static folder and the in-memory maps are served: no URL names a file.
"""

from __future__ import annotations

import base64
import hashlib
import json
import re
import time
from importlib import resources
from pathlib import Path

import networkx as nx
from fastapi import FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.middleware.trustedhost import TrustedHostMiddleware

from questmaps.errors import BundleError, InputError, QuestmapsError
from questmaps.serve.catalog import MapEntry, build_catalog
from questmaps.serve.params import ServeParams
from questmaps.serve.payload import (
    cloud_bytes,
    map_payload,
    query_payload,
    raster_png,
    room_payload,
    route_payload,
)

STATIC = Path(str(resources.files("questmaps.serve") / "static"))


class ApiError(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status, self.message = status, message


def _user_message(exc: QuestmapsError) -> str:
    """The error's message without the absolute path of the bundle (the page names the map)."""
    text = str(exc)
    if exc.path is not None and text.startswith(f"{exc.path}: "):
        name = exc.path.name
        return f"{name}: {text[len(str(exc.path)) + 2:]}"
    return text


def _csp() -> str:
    """Content-Security-Policy: everything from this server only; the page's one inline script
    (its import map) allowed by hash."""
    html = (STATIC / "index.html").read_text()
    hashes = [
        "'sha256-" + base64.b64encode(hashlib.sha256(m.encode()).digest()).decode() + "'"
        for m in re.findall(r"<script type=\"importmap\">(.*?)</script>", html, re.S)
    ]
    return (
        "default-src 'self'; script-src 'self' " + " ".join(hashes) + "; style-src 'self'; "
        "img-src 'self' data:; connect-src 'self'; object-src 'none'; base-uri 'none'; "
        "frame-ancestors 'none'"
    )


def create_app(
    path: str | Path,
    *,
    params: ServeParams | None = None,
    embedder=None,
    allowed_hosts: list[str] | None = None,
    runtime: str = "auto",
) -> FastAPI:
    """The app serving the bundle (or folder of bundles) at ``path``.

    Reads every bundle now: BundleError / InputError here, before anything listens, when there is
    no readable map. params: limits (default ``ServeParams()``); embedder: a text embedder for all
    maps (tests), default each bundle's own. allowed_hosts: the Host headers answered (others get
    400, so a web page elsewhere cannot reach a loopback server through DNS rebinding); None:
    any. runtime: where the bundles' text encoders run (``auto`` | ``onnx`` | ``torch``).
    """
    p = params or ServeParams()
    catalog = build_catalog(path, embedder=embedder, runtime=runtime)
    csp = _csp()
    app = FastAPI(
        title="questmaps viewer",
        summary="Rooms, doorways, objects and text queries of questmaps map bundles.",
        version="1.0",
        docs_url=None,  # FastAPI's own pages load their scripts from a CDN; /docs is ours
        redoc_url=None,
    )
    app.state.catalog = catalog
    app.state.params = p

    @app.middleware("http")
    async def timing_and_headers(request: Request, call_next):
        t0 = time.perf_counter()
        response = await call_next(request)
        response.headers["Server-Timing"] = f"app;dur={1000 * (time.perf_counter() - t0):.2f}"
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["Content-Security-Policy"] = csp
        response.headers["Referrer-Policy"] = "no-referrer"
        return response

    @app.exception_handler(ApiError)
    async def api_error(_request: Request, exc: ApiError):
        return JSONResponse({"detail": exc.message}, status_code=exc.status)

    @app.exception_handler(QuestmapsError)
    async def user_error(_request: Request, exc: QuestmapsError):
        status = 409 if isinstance(exc, BundleError) else 422
        return JSONResponse({"detail": _user_message(exc)}, status_code=status)

    @app.exception_handler(RequestValidationError)
    async def bad_request(_request: Request, exc: RequestValidationError):
        parts = []
        for e in exc.errors():
            where = ".".join(str(x) for x in e.get("loc", ())[1:]) or "request"
            parts.append(f"{where}: {e.get('msg', 'invalid')}")
        return JSONResponse({"detail": "; ".join(parts)}, status_code=422)

    def entry(map_id: str | None) -> MapEntry:
        if map_id is None:
            ok = [e for e in catalog.values() if e.ok]
            if len(catalog) == 1 and ok:
                return ok[0]
            raise ApiError(400, f"several maps are served; name one with map= ({_ids(catalog)})")
        e = catalog.get(map_id)
        if e is None:
            raise ApiError(404, f"no map {map_id!r} (maps: {_ids(catalog)})")
        if not e.ok:
            raise ApiError(409, f"map {map_id!r} cannot be read: {e.error}")
        return e

    MapQ = Query(None, alias="map", max_length=200, description="a map id from /api/maps")

    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    @app.get("/docs", include_in_schema=False)
    def docs():
        return FileResponse(STATIC / "docs.html", headers={"Cache-Control": "no-cache"})

    @app.get("/api/maps", summary="The maps served")
    def maps() -> list[dict]:
        out = []
        for e in catalog.values():
            if e.ok:
                b = e.topomap.bundle
                out.append({"map_id": e.map_id, "ok": True, "scene_id": b.scene_id,
                            "rooms": len(b.rooms), "levels": len(b.levels),
                            "objects": len(b.objects), "queryable": len(e.topomap._room_ids) > 0})
            else:
                out.append({"map_id": e.map_id, "ok": False, "error": e.error})
        return out

    @app.get("/api/map", summary="Levels, rooms, doorways and the room graph of one map",
             response_class=JSONResponse)
    def get_map(map_id: str | None = MapQ) -> Response:
        e = entry(map_id)
        if "map" not in e.cache:  # built and encoded once: a 1,000-room map is ~1 MB of JSON
            e.cache["map"] = _json_bytes(map_payload(e.topomap, map_id=e.map_id))
        return Response(e.cache["map"], media_type="application/json")

    @app.get("/api/graph", summary="The whole graph: levels > rooms > objects (node-link JSON)")
    def get_graph(map_id: str | None = MapQ) -> dict:
        return nx.node_link_data(entry(map_id).topomap.graph, edges="edges")

    @app.get("/api/query", summary="Rooms ranked by similarity to a text query, with objects",
             response_class=JSONResponse)
    def get_query(
        q: str = Query(..., min_length=1, max_length=p.max_query_chars,
                       description='what to look for, e.g. "a place to cook"'),
        top_k: int = Query(5, ge=1, le=p.max_top_k, description="how many rooms to list"),
        map_id: str | None = MapQ,
    ) -> Response:
        if not q.strip():
            raise ApiError(422, 'q: the query is empty; ask for something, e.g. "a place to cook"')
        out = query_payload(entry(map_id).topomap, q, top_k=top_k,
                            objects_per_room=p.objects_per_room)
        return Response(_json_bytes(out), media_type="application/json")

    @app.get("/api/route", summary="The route through doorways between two rooms")
    def get_route(
        from_: str = Query(..., alias="from", min_length=1, max_length=100,
                           description="room id or label"),
        to: str = Query(..., min_length=1, max_length=100, description="room id or label"),
        map_id: str | None = MapQ,
    ) -> dict:
        return route_payload(entry(map_id).topomap, from_, to)

    @app.get("/api/rooms/{room_id}", summary="One room and its objects")
    def get_room(room_id: int, map_id: str | None = MapQ) -> dict:
        try:
            return room_payload(entry(map_id).topomap, room_id)
        except InputError as exc:
            raise ApiError(404, _user_message(exc)) from None

    @app.get("/api/cloud", summary="The stored point cloud, subsampled (binary)",
             response_class=Response,
             responses={200: {"content": {"application/octet-stream": {}},
                              "description": "little-endian float32 x y z per point, then int32 "
                                             "room id per point (-1: outside rooms); "
                                             "X-Point-Count gives the number of points"}})
    def get_cloud(map_id: str | None = MapQ) -> Response:
        e = entry(map_id)
        if "cloud" not in e.cache:
            e.cache["cloud"] = cloud_bytes(e.topomap, max_points=p.cloud_max_points)
        data, n = e.cache["cloud"]
        if n == 0:
            raise ApiError(404, "this bundle stores no point cloud (points.npz)")
        return Response(data, media_type="application/octet-stream",
                        headers={"X-Point-Count": str(n), "Cache-Control": "max-age=3600"})

    @app.get("/api/levels/{level}/raster.png", summary="A level's density raster (PNG)",
             response_class=Response,
             responses={200: {"content": {"image/png": {}},
                              "description": "grey where points fell, transparent elsewhere; "
                                             "/api/map gives where it lies (levels[].raster)"}})
    def get_raster(level: int, map_id: str | None = MapQ) -> Response:
        e = entry(map_id)
        key = f"raster/{level}"
        if key not in e.cache:
            raster = next((r for r in e.topomap.bundle.rasters if r.level == level), None)
            if raster is None:
                raise ApiError(404, f"no raster for level {level} in this bundle")
            e.cache[key] = raster_png(raster)
        return Response(e.cache[key], media_type="image/png",
                        headers={"Cache-Control": "max-age=3600"})

    for e in catalog.values():  # the first page load should not wait for these
        if e.ok:
            e.cache["map"] = _json_bytes(map_payload(e.topomap, map_id=e.map_id))
            if e.topomap.bundle.embedder and len(e.topomap._room_ids):
                query_payload(e.topomap, "a place to warm up", top_k=1, objects_per_room=1)

    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    if allowed_hosts is not None:
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=allowed_hosts)
    return app


def _json_bytes(doc: dict) -> bytes:
    """Compact JSON, without FastAPI's per-value encoder (slow on thousands of numbers)."""
    return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()


def _ids(catalog: dict[str, MapEntry]) -> str:
    return ", ".join(catalog) or "none"
