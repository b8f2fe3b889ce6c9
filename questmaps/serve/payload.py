"""What the viewer's API returns, as JSON-ready dicts (and the cloud as bytes), from a TopoMap.

Coordinates are world metres (x, y on the floor plan, z up), as in the bundle.
"""

from __future__ import annotations

import numpy as np

from questmaps.topomap import TopoMap, answer

UNLABELED_COLOR = "#bdbdbd"


def _hex(rgb) -> str:
    r, g, b = (int(round(float(c) * 255)) for c in rgb[:3])
    return f"#{r:02x}{g:02x}{b:02x}"


def _room_types() -> list[str]:
    """The 23 room types in the order of ``questmaps/data/room_types.csv`` (``ROOM_LABELS``)."""
    import csv
    from importlib import resources

    text = (resources.files("questmaps.data") / "room_types.csv").read_text()
    return [row["name"] for row in csv.DictReader(text.splitlines())]


def label_colors(labels) -> dict[str, str]:
    """A fixed colour per room label, by the label's index among the 23 room types (so a label
    has the same colour in every map): tab20, then tab20b for the last three; labels that are no
    room type are grey."""
    import matplotlib

    index = {name: i for i, name in enumerate(_room_types())}
    tab20, tab20b = matplotlib.colormaps["tab20"], matplotlib.colormaps["tab20b"]

    def color(i: int) -> str:
        return _hex(tab20(i)) if i < 20 else _hex(tab20b(((i - 20) * 4) % 20))

    return {lab: color(index[lab]) if lab in index else UNLABELED_COLOR for lab in sorted(set(labels))}


def similarity_scale(n: int = 11) -> list[str]:
    """``n`` hex stops of the heatmap PNGs' colour scale (viridis), least to most similar."""
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    return [_hex(cmap(x)) for x in np.linspace(0.0, 1.0, n)]


def similarity_hex(scores: dict[int, float]) -> dict[int, str]:
    """Room id -> hex colour of its score on the scale of ``viz.heatmap.similarity_colors``
    (viridis over the min-max normalised scores), in one colormap call."""
    import matplotlib

    if not scores:
        return {}
    ids = np.fromiter(scores, np.int64, len(scores))
    vals = np.fromiter(scores.values(), np.float64, len(scores))
    lo, hi = vals.min(), vals.max()
    span = hi - lo if hi > lo else 1.0
    rgb = np.rint(matplotlib.colormaps["viridis"]((vals - lo) / span)[:, :3] * 255).astype(int)
    packed = (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]
    return dict(zip(ids.tolist(), (f"#{v:06x}" for v in packed.tolist())))


def _geometries(polys) -> list[dict]:
    """Shapely Polygons as GeoJSON geometries (coordinates rounded to the millimetre), read in
    one vectorised pass over all their rings."""
    import shapely

    arr = np.asarray(polys, dtype=object).reshape(-1)
    if len(arr) == 0:
        return []
    rings, owner = [], []
    ext = shapely.get_exterior_ring(arr)
    n_int = shapely.get_num_interior_rings(arr)
    for k, poly in enumerate(arr):
        if poly.is_empty:
            continue
        rings.append(ext[k])
        owner.append(k)
        for j in range(int(n_int[k])):  # holes are rare: a loop over them is cheap
            rings.append(shapely.get_interior_ring(poly, j))
            owner.append(k)
    coords, idx = shapely.get_coordinates(np.asarray(rings, dtype=object), return_index=True)
    flat = np.round(coords, 3).tolist()  # one conversion, then list slices
    bounds = np.searchsorted(idx, np.arange(len(rings) + 1)).tolist()
    out = [{"type": "Polygon", "coordinates": []} for _ in arr]
    for r, k in enumerate(owner):
        out[k]["coordinates"].append(flat[bounds[r]:bounds[r + 1]])
    return out


def _point(geom) -> list[float]:
    c = geom.centroid
    return [round(c.x, 3), round(c.y, 3)]


def map_payload(tm: TopoMap, *, map_id: str) -> dict:
    """Levels, rooms (label, area, centroid, GeoJSON polygon), doorways, the room graph, bounds."""
    b, g = tm.bundle, tm.graph
    has_emb = {int(i) for i in tm._room_ids}
    rooms = []
    room_geoms = _geometries([r.polygon for r in b.rooms])
    door_geoms = _geometries([t.polygon for t in b.transitions])
    for r, geom in zip(b.rooms, room_geoms):
        node = g.nodes[f"room/{r.room_id}"]
        rooms.append(
            {
                "room_id": r.room_id,
                "level": r.level,
                "label": r.label,
                "label_score": node["label_score"],
                "area_m2": node["area_m2"],
                "centroid": node["centroid"],
                "num_objects": int(len(tm._objects_by_room[r.room_id])),
                "queryable": r.room_id in has_emb,
                "geometry": geom,
            }
        )
    doorways = [
        {
            "transition_id": t.transition_id,
            "level": t.level,
            "room_a": t.room_a,
            "room_b": t.room_b,
            "center": None if t.polygon.is_empty else _point(t.polygon),
            "geometry": dgeom,
        }
        for t, dgeom in zip(b.transitions, door_geoms)
    ]
    edges = [
        {
            "a": g.nodes[u]["room_id"],
            "b": g.nodes[v]["room_id"],
            "transitions": list(d["transitions"]),
            "length_m": d["weight"],
        }
        for u, v, d in g.edges(data=True)
        if d.get("relation") == "transition"
    ]
    level_ids = sorted({lv.index for lv in b.levels} | {r.level for r in b.rooms})
    levels = []
    for k in level_ids:
        lv = next((x for x in b.levels if x.index == k), None)
        polys = [r.polygon for r in b.rooms if r.level == k and not r.polygon.is_empty]
        polys += [t.polygon for t in b.transitions if t.level == k and not t.polygon.is_empty]
        bounds = None
        if polys:
            xy = np.array([p.bounds for p in polys])
            bounds = [float(xy[:, 0].min()), float(xy[:, 1].min()), float(xy[:, 2].max()),
                      float(xy[:, 3].max())]
        raster = next((x for x in b.rasters if x.level == k), None)
        levels.append(
            {
                "index": k,
                "raster": None if raster is None else raster_extent(raster),
                "floor_z": None if lv is None else lv.floor_z,
                "ceiling_z": None if lv is None else lv.ceiling_z,
                "rooms": sum(r.level == k for r in b.rooms),
                "bounds": bounds,
            }
        )
    return {
        "map_id": map_id,
        "scene_id": b.scene_id,
        "embedder": b.embedder,
        "segmenter": b.meta.get("segmenter"),
        "labeler": b.meta.get("labeler"),
        "levels": levels,
        "rooms": rooms,
        "doorways": doorways,
        "edges": edges,
        "label_colors": label_colors([r.label for r in b.rooms]),
        "similarity_scale": similarity_scale(),
        "has_cloud": b.points is not None and len(b.points) > 0,
        "counts": {"rooms": len(b.rooms), "doorways": len(b.transitions),
                   "objects": len(b.objects)},
    }


def query_payload(tm: TopoMap, text: str, *, top_k: int, objects_per_room: int) -> dict:
    """``topomap.answer`` (the ranking of ``questmaps query``) plus every room's score and colour."""
    out = answer(tm, text, top_k=top_k, objects_per_room=objects_per_room)
    scores = tm.room_scores(text)
    keys = [str(k) for k in scores]
    vals = np.round(np.fromiter(scores.values(), np.float64, len(scores)), 4)
    out["scores"] = dict(zip(keys, vals.tolist()))
    out["colors"] = dict(zip(keys, similarity_hex(scores).values()))
    if len(vals):
        out["score_range"] = [float(vals.min()), float(vals.max())]
    return out


def room_payload(tm: TopoMap, room_id: int) -> dict:
    """One room: its facts, its objects (caption, centroid) and the rooms a doorway joins it to."""
    objs = tm.objects_in(room_id)  # InputError for an unknown room
    node = tm.graph.nodes[f"room/{room_id}"]
    neighbours = sorted(
        tm.graph.nodes[v]["room_id"]
        for v, d in tm.graph[f"room/{room_id}"].items()
        if d.get("relation") == "transition"
    )
    return {
        "room_id": room_id,
        "level": node["level"],
        "label": node["label"],
        "label_score": node["label_score"],
        "area_m2": node["area_m2"],
        "centroid": node["centroid"],
        "neighbours": neighbours,
        "objects": [
            {"object_id": o.object_id, "caption": o.caption,
             "centroid": [round(v, 3) for v in o.centroid]}
            for o in objs
        ],
    }


def route_payload(tm: TopoMap, from_spec: str, to_spec: str) -> dict:
    """The route through doorways between two rooms (ids or labels), with a polyline to draw:
    room centroid, doorway centre, room centroid, ... as [x, y, level] (world XY metres).
    ``route`` None (and a ``note``) when no doorways join them; InputError for an unknown room."""
    a, b = tm.resolve_room(from_spec), tm.resolve_room(to_spec)
    if not tm.connected(a, b):
        return {"from": a, "to": b, "route": None,
                "note": f"no route through doorways from room {a} to room {b}"}
    r = tm.route(a, b)
    doors = {t.transition_id: t for t in tm.bundle.transitions}
    level = {rid: tm.bundle.room(rid).level for rid in r.rooms}
    cent = {rid: [*tm.graph.nodes[f"room/{rid}"]["centroid"], level[rid]] for rid in r.rooms}
    line = [cent[r.rooms[0]]]
    for rid, tid in zip(r.rooms[1:], r.transitions):
        t = doors[tid]
        if not t.polygon.is_empty:
            line.append([*_point(t.polygon), t.level])
        line.append(cent[rid])
    return {
        "from": a,
        "to": b,
        "route": {
            "rooms": list(r.rooms),
            "labels": [tm.bundle.room(i).label for i in r.rooms],
            "levels": [tm.bundle.room(i).level for i in r.rooms],
            "transitions": list(r.transitions),
            "length_m": r.length_m,
            "polyline": line,
        },
    }


def cloud_bytes(tm: TopoMap, *, max_points: int, seed: int = 0) -> tuple[bytes, int]:
    """The stored cloud, subsampled to ``max_points``, as little-endian bytes: float32 (N, 3)
    positions (world metres) then int32 (N,) room ids (-1: outside rooms). Returns (bytes, N)."""
    b = tm.bundle
    if b.points is None or len(b.points) == 0:
        return b"", 0
    pts = np.asarray(b.points, np.float32)
    rid = np.asarray(b.point_rooms, np.int32)
    if len(pts) > max_points:
        keep = np.sort(np.random.default_rng(seed).choice(len(pts), max_points, replace=False))
        pts, rid = pts[keep], rid[keep]
    data = np.ascontiguousarray(pts, "<f4").tobytes() + np.ascontiguousarray(rid, "<i4").tobytes()
    return data, len(pts)


def raster_extent(raster) -> dict:
    """Where the level's raster image lies on the plan: lower-left corner and size (world m)."""
    g = raster.grid
    return {"x0": g.origin_x, "y0": g.origin_y, "width_m": g.width * g.cell,
            "height_m": g.height * g.cell, "cell_m": g.cell}


def raster_png(raster) -> bytes:
    """The level's density channel as a PNG to lay under the plan: grey, darker where more points
    fell (walls), transparent where none; the top image row is the largest y."""
    import io

    from PIL import Image

    d = np.clip(np.nan_to_num(np.asarray(raster.density, np.float32)), 0.0, 1.0)[::-1]
    rgba = np.zeros((*d.shape, 4), np.uint8)
    rgba[..., :3] = np.rint(235 - 200 * np.sqrt(d))[..., None].astype(np.uint8)
    rgba[..., 3] = np.where(d > 0, 255, 0).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(rgba, "RGBA").save(buf, format="PNG", optimize=True)
    return buf.getvalue()
