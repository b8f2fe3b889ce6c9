"""Door annotations of a Matterport3D scan: one GeoJSON file per scan (``docs/door_annotations.md``).

A FeatureCollection of doorway polygons (world XY metres, the scan's own frame) with, per
feature, the level and the two regions it joins. The first version is derived from the
``.house`` portals (``derive_annotations``); people then edit the file by hand (move a polygon,
fix its regions, add a doorway the portals miss, mark a wrong one ``"status": "deleted"``).
Re-deriving never overwrites a feature that is already there (``merge_annotations``), so hand
edits survive a newer importer. The importer takes its transitions from this file whenever one
exists for the scan, and the evaluation reads them from the imported scene folders.
"""

from __future__ import annotations

import json
from pathlib import Path

from shapely.geometry import Polygon, box, mapping, shape
from shapely.validation import explain_validity

from questmaps.errors import InputError
from questmaps.io.atomic import atomic_path
from questmaps.scene import TransitionGT

SCHEMA_NAME = "questmaps.door_annotations"
SCHEMA_VERSION = "1.0"
KINDS = ("door_open", "door_closed", "opening", "stairs")
ORIGINS = ("portal", "hand")
STATUSES = ("ok", "deleted")
DEFAULT_MARGIN_M = 0.15  # into both rooms, as the synthetic benchmark's doorway regions
MAX_DOOR_SPAN_M = 6.0  # longest side of a plausible doorway polygon (validation only)


def annotation_path(annotations_dir: str | Path, scan: str) -> Path:
    """Where the annotations of ``scan`` live: ``<annotations_dir>/<scan>.geojson``."""
    return Path(annotations_dir) / f"{scan}.geojson"


def portal_footprint(bbox, poly_a: Polygon | None, poly_b: Polygon | None, *,
                     margin_m: float = DEFAULT_MARGIN_M) -> Polygon:
    """The doorway region of a portal: its XY box, widened across the wall until it reaches into
    both regions' floor outlines by ``margin_m``.

    bbox: (6,) xlo ylo zlo xhi yhi zhi (m). A portal is a vertical rectangle in a wall, so its
    box is thin across the wall (often zero); the wall thickness is read from the distance of
    the portal to each region outline.
    """
    xlo, ylo, xhi, yhi = float(bbox[0]), float(bbox[1]), float(bbox[3]), float(bbox[4])
    dx, dy = xhi - xlo, yhi - ylo
    core = box(xlo, ylo, max(xhi, xlo + 1e-3), max(yhi, ylo + 1e-3))
    reach = [core.distance(p) for p in (poly_a, poly_b) if p is not None and not p.is_empty]
    across = (max(reach) if reach else 0.0) + margin_m
    if dx >= dy:  # the wall runs along x: widen in y
        return box(xlo, ylo - across, xhi, yhi + across)
    return box(xlo - across, ylo, xhi + across, yhi)


def _feature(fid: str, poly: Polygon, *, level: int, regions: tuple[int, int], kind: str,
             origin: str, portal: int | None, label: str = "") -> dict:
    return {
        "type": "Feature",
        "id": fid,
        "geometry": mapping(poly),
        "properties": {
            "level": int(level), "regions": [int(regions[0]), int(regions[1])], "kind": kind,
            "has_lintel": True, "origin": origin, "portal": portal,
            "label": label, "status": "ok",
        },
    }


def _empty_doc(scan: str) -> dict:
    return {"type": "FeatureCollection", "schema": SCHEMA_NAME, "version": SCHEMA_VERSION,
            "scan": scan, "revision": 1, "units": "m", "features": []}


def derive_annotations(house, *, margin_m: float = DEFAULT_MARGIN_M) -> dict:
    """A first annotation document from the portals of an ``MPHouse``: one feature per portal
    between two different regions that have floor outlines. Regions on different levels give
    ``kind`` ``stairs`` (level = the lower region's level), others ``opening``."""
    regions = {r.index: r for r in house.regions}
    doc = _empty_doc(house.name)
    for p in house.portals:
        a, b = regions.get(p.region_a), regions.get(p.region_b)
        if a is None or b is None or a.index == b.index or a.polygon is None or b.polygon is None:
            continue
        lo, hi = sorted((a, b), key=lambda r: r.index)
        kind = "stairs" if a.level != b.level else "opening"
        level = min(a.level, b.level) if kind == "stairs" else a.level
        poly = portal_footprint(p.bbox, a.polygon, b.polygon, margin_m=margin_m)
        doc["features"].append(_feature(f"portal-{p.index}", poly, level=level,
                                        regions=(lo.index, hi.index), kind=kind,
                                        origin="portal", portal=p.index, label=p.label))
    return doc


def merge_annotations(existing: dict, derived: dict) -> dict:
    """``existing`` plus the derived features of portals it does not hold yet. Every existing
    feature is kept as it is (edited, hand-added or marked deleted); the revision goes up by one
    when something was added."""
    have = {f["properties"].get("portal") for f in existing["features"]
            if f.get("properties", {}).get("portal") is not None}
    ids = {f.get("id") for f in existing["features"]}
    added = [f for f in derived["features"] if f["properties"]["portal"] not in have and f["id"] not in ids]
    out = dict(existing)
    out["features"] = list(existing["features"]) + added
    if added:
        out["revision"] = int(existing.get("revision", 1)) + 1
    return out


def write_annotations(doc: dict, path: str | Path) -> Path:
    """Write an annotation document (atomically, one feature per line for readable diffs)."""
    path = Path(path)
    head = {k: v for k, v in doc.items() if k != "features"}
    body = ",\n".join("    " + json.dumps(f, sort_keys=True) for f in doc["features"])
    text = json.dumps(head, indent=2, sort_keys=True)[:-2] + ',\n  "features": [\n' + body + "\n  ]\n}\n"
    if not doc["features"]:
        text = json.dumps(head | {"features": []}, indent=2, sort_keys=True) + "\n"
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path


def update_annotations(house, path: str | Path, *, margin_m: float = DEFAULT_MARGIN_M) -> dict:
    """Create ``path`` from the house's portals, or add the portals it lacks (hand edits kept).
    Refuses to touch a file with problems (``InputError`` naming the first)."""
    path = Path(path)
    derived = derive_annotations(house, margin_m=margin_m)
    doc = merge_annotations(read_annotations(path), derived) if path.exists() else derived
    write_annotations(doc, path)
    return doc


def _problems_of_feature(i: int, f, known_regions: dict[int, int] | None) -> list[str]:
    fid = f.get("id", "?") if isinstance(f, dict) else "?"
    where = f"feature {i} ({fid})"
    if not isinstance(f, dict) or f.get("type") != "Feature":
        return [f"{where}: not a GeoJSON Feature"]
    out = []
    props = f.get("properties")
    if not isinstance(props, dict):
        return [f"{where}: no properties object"]
    try:
        geom = shape(f.get("geometry") or {})
    except Exception as exc:  # noqa: BLE001 - shapely raises several types for bad GeoJSON
        return [f"{where}: unreadable geometry ({exc.__class__.__name__}: {exc})"]
    if geom.geom_type != "Polygon":
        out.append(f"{where}: geometry must be a Polygon, got {geom.geom_type}")
    elif geom.is_empty:
        out.append(f"{where}: empty polygon")
    elif not geom.is_valid:
        out.append(f"{where}: invalid polygon ({explain_validity(geom)})")
    elif geom.area <= 0:
        out.append(f"{where}: polygon of zero area")
    else:
        x0, y0, x1, y1 = geom.bounds
        if max(x1 - x0, y1 - y0) > MAX_DOOR_SPAN_M:
            out.append(f"{where}: polygon spans {max(x1 - x0, y1 - y0):.1f} m, more than a doorway "
                       f"({MAX_DOOR_SPAN_M} m); wrong units?")
    level = props.get("level")
    if not isinstance(level, int) or isinstance(level, bool):
        out.append(f"{where}: level must be an integer, got {level!r}")
    regs = props.get("regions")
    if (not isinstance(regs, list) or len(regs) != 2
            or not all(isinstance(r, int) and not isinstance(r, bool) for r in regs)):
        out.append(f"{where}: regions must be a list of two region indices, got {regs!r}")
    elif regs[0] == regs[1]:
        out.append(f"{where}: joins region {regs[0]} to itself")
    elif known_regions is not None:
        missing = [r for r in regs if r not in known_regions]
        if missing:
            out.append(f"{where}: region(s) {missing} are not regions with an outline in the house")
    for key, allowed in (("kind", KINDS), ("origin", ORIGINS), ("status", STATUSES)):
        if props.get(key, allowed[0] if key == "status" else None) not in allowed:
            out.append(f"{where}: {key} must be one of {list(allowed)}, got {props.get(key)!r}")
    return out


def annotation_problems(doc, *, known_regions: dict[int, int] | None = None) -> list[str]:
    """Problems of a parsed annotation document (empty list: valid). known_regions: region index
    -> level of the house, to check the regions exist."""
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        return ["not a GeoJSON FeatureCollection"]
    out = []
    if doc.get("schema") != SCHEMA_NAME:
        out.append(f"schema must be {SCHEMA_NAME!r}, got {doc.get('schema')!r}")
    version = str(doc.get("version", ""))
    if version.split(".")[0] != SCHEMA_VERSION.split(".")[0]:
        out.append(f"version {doc.get('version')!r} is not supported (this questmaps reads {SCHEMA_VERSION})")
    if not isinstance(doc.get("scan"), str) or not doc.get("scan"):
        out.append("no scan id (field 'scan')")
    rev = doc.get("revision")
    if not isinstance(rev, int) or isinstance(rev, bool) or rev < 1:
        out.append(f"revision must be an integer >= 1, got {rev!r}")
    feats = doc.get("features")
    if not isinstance(feats, list):
        return out + ["features must be a list"]
    seen: dict = {}
    for i, f in enumerate(feats):
        out += _problems_of_feature(i, f, known_regions)
        fid = f.get("id") if isinstance(f, dict) else None
        if fid is None:
            out.append(f"feature {i}: no id")
        elif fid in seen:
            out.append(f"feature {i} ({fid}): same id as feature {seen[fid]}")
        else:
            seen[fid] = i
    return out


def _load_json(path: Path):
    if not path.is_file():
        raise InputError("annotation file not found", path)
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON ({exc.msg} at line {exc.lineno})", path) from None
    except UnicodeDecodeError:
        raise InputError("not a text file", path) from None


def validate_annotations(path: str | Path, *, house=None) -> list[str]:
    """Every problem of an annotation file, each a line starting with the file name (empty:
    valid). With ``house`` (an ``MPHouse``), its regions are checked to exist."""
    path = Path(path)
    try:
        doc = _load_json(path)
    except InputError as exc:
        return [str(exc)]
    known = None if house is None else {r.index: r.level for r in house.regions if r.polygon is not None}
    return [f"{path}: {p}" for p in annotation_problems(doc, known_regions=known)]


def read_annotations(path: str | Path) -> dict:
    """A valid annotation document; ``InputError`` naming the file and its first problem."""
    path = Path(path)
    doc = _load_json(path)
    problems = annotation_problems(doc)
    if problems:
        more = f" (and {len(problems) - 1} more; run the validator)" if len(problems) > 1 else ""
        raise InputError(problems[0] + more, path)
    return doc


def annotations_to_transitions(doc: dict, *, room_level: dict[int, int]) -> list[TransitionGT]:
    """Transitions of the features not marked deleted whose two regions are rooms of the scene.

    room_level: room id (= region index) -> the scene's level index of that room; a transition
    lies on the lower level of its two rooms.
    """
    out = []
    for k, f in enumerate(doc["features"]):
        p = f["properties"]
        if p.get("status", "ok") == "deleted":
            continue
        a, b = sorted(int(r) for r in p["regions"])
        if a not in room_level or b not in room_level:
            continue
        out.append(TransitionGT(k, min(room_level[a], room_level[b]), shape(f["geometry"]), a, b,
                                p.get("kind", "opening"), bool(p.get("has_lintel", True))))
    return out


def derive_file(house_file: str | Path, out_dir: str | Path, *, margin_m: float = DEFAULT_MARGIN_M) -> Path:
    """Create or update ``<out_dir>/<scan>.geojson`` from a ``.house`` file (hand edits kept).
    What ``questmaps annotations derive`` runs."""
    from questmaps.datasets.matterport3d import read_house

    house = read_house(house_file)
    path = annotation_path(out_dir, house.name)
    update_annotations(house, path, margin_m=margin_m)
    return path


def validate_files(paths, *, mp3d_root: str | Path | None = None) -> list[str]:
    """Problems of several annotation files (what ``questmaps annotations validate`` prints).
    With ``mp3d_root``, each file's regions are checked against ``<root>/<scan>/...house``."""
    from questmaps.datasets.matterport3d import read_house

    out: list[str] = []
    for p in paths:
        p = Path(p)
        house = None
        if mp3d_root is not None:
            house_file = Path(mp3d_root) / p.stem / "house_segmentations" / f"{p.stem}.house"
            try:
                house = read_house(house_file)
            except InputError as exc:
                out.append(str(exc))
                continue
        out += validate_annotations(p, house=house)
    return out
