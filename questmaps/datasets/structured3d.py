"""Structured3D ``scene_<id>/annotation_3d.json`` -> rooms, doors (as transitions) and windows.

The file is in millimetres, z up, floor at z = 0 (see DESIGN.md). A room is a semantic whose
type is a room type; its outline is the loop of the lines of its floor plane, without the lines
that belong to door and window planes (the holes cut into walls), polygonised and converted to
metres. A door or window is a semantic of that type: its footprint is the XY extent of the
junctions of its planes, a thin rectangle along its wall. A door joins the two rooms nearest to
it (within ``DOOR_REACH_M``); a door that touches one room only (a front door) is kept in
``meta["exterior_doors"]``. Windows are kept in ``meta["windows"]``.

Room types map onto ours through ``questmaps/data/structured3d_room_types.csv``; types without a
counterpart get the label ``unlabeled`` and their Structured3D type is kept in
``meta["source_labels"]``. Official split by scene id: < 3000 train, 3000-3249 val, >= 3250 test.
"""

from __future__ import annotations

import csv
import json
import re
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np
from shapely.geometry import LineString, Polygon
from shapely.ops import polygonize, unary_union

from questmaps.errors import InputError
from questmaps.scene import TransitionGT

MM_PER_M = 1000.0
DOOR_REACH_M = 0.4  # a door's rooms lie within this distance of its segment
DOOR_MARGIN_M = 0.15  # the doorway region reaches this far into both rooms
OPENING_TYPES = ("door", "window")
IGNORED_TYPES = ("outwall",)
_SCENE_ID = re.compile(r"scene_(\d+)$")


@lru_cache(maxsize=1)
def room_type_map() -> dict[str, str]:
    """Structured3D room type -> questmaps label (``unlabeled`` where none corresponds)."""
    text = resources.files("questmaps.data").joinpath("structured3d_room_types.csv").read_text()
    return {r["structured3d_type"]: r["label"] for r in csv.DictReader(text.splitlines())}


def official_split(scene: str | int) -> str:
    """``train`` (< 3000), ``val`` (3000-3249) or ``test`` (>= 3250) of a scene id or name."""
    if isinstance(scene, str):
        m = _SCENE_ID.search(scene)
        if not m:
            raise InputError(f"not a Structured3D scene name (scene_<number>): {scene!r}")
        scene = int(m.group(1))
    return "train" if scene < 3000 else "val" if scene < 3250 else "test"


@dataclass(frozen=True)
class S3DRoom:
    """A room: semantic id, Structured3D type, our label, floor outline (m) and ceiling z (m)."""

    id: int
    type: str
    label: str
    polygon: Polygon
    ceiling_z: float | None


@dataclass(frozen=True)
class S3DOpening:
    """A door or window: segment end points p0, p1 (XY m), thickness (m), z range (m)."""

    id: int
    type: str
    p0: np.ndarray
    p1: np.ndarray
    thickness: float
    zmin: float
    zmax: float


@dataclass(frozen=True)
class S3DAnnotation:
    rooms: list[S3DRoom]
    doors: list[S3DOpening]
    windows: list[S3DOpening]


def _matrix(doc: dict, key: str, rows: int, cols: int, path: Path) -> np.ndarray:
    m = doc.get(key)
    if not isinstance(m, list) or len(m) != rows:
        raise InputError(f"{key} has {len(m) if isinstance(m, list) else 'no'} rows, expected {rows}", path)
    try:
        arr = np.asarray(m, dtype=np.int8)
    except (ValueError, TypeError):
        raise InputError(f"{key} is not a {rows} x {cols} 0/1 matrix (ragged or not numbers)", path) from None
    if arr.shape != (rows, cols) and not (rows == 0 or cols == 0):
        raise InputError(f"{key} is {arr.shape[0]} x {arr.shape[1] if arr.ndim > 1 else '?'}, "
                         f"expected {rows} x {cols}", path)
    return arr.reshape(rows, cols)


def _records(doc: dict, key: str, fields: tuple[str, ...], path: Path) -> list[dict]:
    items = doc.get(key)
    if not isinstance(items, list):
        raise InputError(f"missing or non-list {key!r}", path)
    for i, it in enumerate(items):
        if not isinstance(it, dict) or any(f not in it for f in fields):
            raise InputError(f"{key}[{i}] needs the fields {list(fields)}", path)
        if it["ID"] != i:
            raise InputError(f"{key}[{i}] has ID {it['ID']!r}; IDs must equal their position", path)
    return items


def _load(path: Path) -> dict:
    if not path.is_file():
        raise InputError("annotation_3d.json not found", path)
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON ({exc.msg} at line {exc.lineno})", path) from None
    if not isinstance(doc, dict):
        raise InputError("annotation_3d.json must hold a JSON object", path)
    return doc


def _opening(sem: dict, plane_lines: np.ndarray, line_junctions: np.ndarray, xyz: np.ndarray) -> S3DOpening | None:
    lines = np.flatnonzero(plane_lines[sem["planeID"]].any(axis=0))
    js = np.flatnonzero(line_junctions[lines].any(axis=0))
    if len(js) < 2:
        return None
    p = xyz[js]
    xy = p[:, :2]
    c = xy.mean(axis=0)
    _, _, vt = np.linalg.svd(xy - c, full_matrices=False)
    d = vt[0]
    along = (xy - c) @ d
    across = (xy - c) @ np.array([-d[1], d[0]])
    return S3DOpening(int(sem["ID"]), sem["type"], c + d * along.min(), c + d * along.max(),
                      float(np.ptp(across)), float(p[:, 2].min()), float(p[:, 2].max()))


def read_annotation_3d(path: str | Path) -> S3DAnnotation:
    """Parse and check an ``annotation_3d.json``. ``InputError`` naming the file on malformed
    records, matrices whose size disagrees with the records, unknown semantic types, or rooms
    whose floor lines do not close into an outline."""
    path = Path(path)
    doc = _load(path)
    junctions = _records(doc, "junctions", ("ID", "coordinate"), path)
    lines = _records(doc, "lines", ("ID", "point", "direction"), path)
    planes = _records(doc, "planes", ("ID", "type", "normal", "offset"), path)
    sems = doc.get("semantics")
    if not isinstance(sems, list):
        raise InputError("missing or non-list 'semantics'", path)
    try:
        xyz = np.array([j["coordinate"] for j in junctions], np.float64).reshape(len(junctions), -1)
    except (ValueError, TypeError):
        xyz = np.zeros((0, 0))
    if xyz.shape != (len(junctions), 3) or not np.isfinite(xyz).all():
        raise InputError("junction coordinates must be 3 finite numbers each", path)
    xyz = xyz / MM_PER_M
    plane_lines = _matrix(doc, "planeLineMatrix", len(planes), len(lines), path).astype(bool)
    line_junctions = _matrix(doc, "lineJunctionMatrix", len(lines), len(junctions), path).astype(bool)
    bad = np.flatnonzero(line_junctions.sum(axis=1) != 2)
    if len(bad):
        raise InputError(f"line {int(bad[0])} joins {int(line_junctions[bad[0]].sum())} junctions, not 2", path)
    types = room_type_map()
    for i, s in enumerate(sems):
        if not isinstance(s, dict) or not {"ID", "type", "planeID"} <= set(s):
            raise InputError(f"semantics[{i}] needs the fields ['ID', 'type', 'planeID']", path)
        if s["type"] not in types and s["type"] not in OPENING_TYPES + IGNORED_TYPES:
            raise InputError(f"semantics[{i}] has unknown type {s['type']!r} (room types: "
                             f"{', '.join(types)}; or door, window, outwall)", path)
        ids = s["planeID"]
        if not isinstance(ids, list) or any(not isinstance(p, int) or not 0 <= p < len(planes) for p in ids):
            raise InputError(f"semantics[{i}] planeID must list plane indices < {len(planes)}", path)
    hole_lines = np.zeros(len(lines), bool)
    doors, windows = [], []
    for s in sems:
        if s["type"] in OPENING_TYPES and s["planeID"]:
            hole_lines |= plane_lines[s["planeID"]].any(axis=0)
            o = _opening(s, plane_lines, line_junctions, xyz)
            if o is not None:
                (doors if s["type"] == "door" else windows).append(o)
    rooms = []
    for i, s in enumerate(sems):
        if s["type"] not in types:
            continue
        floor = [p for p in s["planeID"] if planes[p]["type"] == "floor"]
        ceil = [p for p in s["planeID"] if planes[p]["type"] == "ceiling"]
        if not floor:
            raise InputError(f"semantics[{i}] (room {s['ID']}, {s['type']}) has no floor plane", path)
        poly = _outline(floor, plane_lines, line_junctions, xyz, hole_lines)
        if poly is None:
            raise InputError(f"semantics[{i}] (room {s['ID']}): its floor lines do not close into an outline", path)
        cz = None
        if ceil:
            cj = np.flatnonzero(line_junctions[np.flatnonzero(plane_lines[ceil].any(axis=0))].any(axis=0))
            cz = float(np.mean(xyz[cj, 2])) if len(cj) else None
        rooms.append(S3DRoom(int(s["ID"]), s["type"], types[s["type"]], poly, cz))
    return S3DAnnotation(rooms, doors, windows)


def _outline(floor: list[int], plane_lines, line_junctions, xyz, hole_lines) -> Polygon | None:
    on_floor = plane_lines[floor].any(axis=0)
    for mask in (on_floor & ~hole_lines, on_floor):
        segs = [LineString(xyz[np.flatnonzero(line_junctions[k]), :2]) for k in np.flatnonzero(mask)]
        polys = list(polygonize(unary_union(segs))) if segs else []
        if polys:
            merged = unary_union(polys)
            best = merged if merged.geom_type == "Polygon" else max(merged.geoms, key=lambda g: g.area)
            if best.area > 0:
                return Polygon(best.exterior)
    return None


def opening_polygon(o: S3DOpening, reach: float, *, margin_m: float = DOOR_MARGIN_M) -> Polygon:
    """A rectangle along the opening's segment, reaching ``reach + margin_m`` across each side."""
    d = o.p1 - o.p0
    n = np.linalg.norm(d)
    d = d / n if n > 0 else np.array([1.0, 0.0])
    perp = np.array([-d[1], d[0]]) * (max(reach, o.thickness / 2) + margin_m)
    return Polygon([o.p0 - perp, o.p1 - perp, o.p1 + perp, o.p0 + perp])


def door_transitions(ann: S3DAnnotation, *, reach_m: float = DOOR_REACH_M,
                     margin_m: float = DOOR_MARGIN_M) -> tuple[list[TransitionGT], list[dict]]:
    """Transitions (level 0) of the doors between two rooms, and the doors that touch one room
    or none (``{"id", "polygon_wkt", "rooms"}`` records)."""
    out, exterior = [], []
    for o in ann.doors:
        seg = LineString([o.p0, o.p1])
        near = sorted((seg.distance(r.polygon), r.id) for r in ann.rooms)
        near = [(dist, rid) for dist, rid in near if dist <= reach_m + o.thickness / 2][:2]
        reach = max((dist for dist, _ in near), default=0.0)
        poly = opening_polygon(o, reach, margin_m=margin_m)
        if len(near) < 2:
            exterior.append({"id": o.id, "polygon_wkt": poly.wkt, "rooms": [rid for _, rid in near]})
            continue
        a, b = sorted(rid for _, rid in near)
        out.append(TransitionGT(len(out), 0, poly, a, b, "door_open", True))
    return out, exterior


def window_records(ann: S3DAnnotation, *, reach_m: float = DOOR_REACH_M) -> list[dict]:
    """Windows as JSON-able records: id, footprint WKT, z range (m), the rooms they light."""
    out = []
    for o in ann.windows:
        seg = LineString([o.p0, o.p1])
        rooms = [r.id for r in ann.rooms if seg.distance(r.polygon) <= reach_m + o.thickness / 2]
        out.append({"id": o.id, "polygon_wkt": opening_polygon(o, 0.0, margin_m=0.05).wkt,
                    "zmin": round(o.zmin, 4), "zmax": round(o.zmax, 4), "rooms": rooms})
    return out
