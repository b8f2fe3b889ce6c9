"""Matterport3D ``house_segmentations/<scan>.house`` reader: levels, regions (with floor polygons),
portals, categories and objects, and their conversion to questmaps records.

Format (see DESIGN.md): first line ``ASCII 1.1``, then blocks H, L*, R*, P(portal)*, S*, V*,
P(panorama)*, I*, C*, O*, E*. Portals and panoramas both start with ``P``; a ``P`` before any S/V
record is a portal, after them a panorama. A region's floor outline is the polygon of the V
records of its S surfaces (several surfaces are united); its height is the R height, or
bbox zmax - pz when that is <= 0. Units are metres, z up, as in questmaps.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon
from shapely.ops import unary_union

from questmaps.errors import InputError
from questmaps.label.room_types import label_from_mp3d_code
from questmaps.scene import Level

# mpcat40 classes that are structure or nothing, not objects a room is recognised by.
NON_OBJECT_MPCAT40 = frozenset({"void", "wall", "floor", "ceiling", "unlabeled", "misc", "objects", ""})


@dataclass(frozen=True)
class MPRegion:
    """An R record. code: the one-character region code; label: questmaps room label (or
    ``unlabeled``); center (3,), bbox (6,) = xlo ylo zlo xhi yhi zhi (m); polygon: floor outline
    in world XY (None when the region has no surface vertices)."""

    index: int
    level: int
    code: str
    label: str
    center: np.ndarray
    bbox: np.ndarray
    height: float
    polygon: Polygon | None


@dataclass(frozen=True)
class MPPortal:
    """A portal (doorway) joining regions ``region_a`` and ``region_b``; bbox (6,) m."""

    index: int
    region_a: int
    region_b: int
    label: str
    bbox: np.ndarray


@dataclass(frozen=True)
class MPCategory:
    index: int
    mapping_index: int
    name: str
    mpcat40_index: int
    mpcat40: str


@dataclass(frozen=True)
class MPObject:
    """An O record: oriented box with centre (3,), axes (3, 3) (columns a0, a1, a2 = a0 x a1) and
    half extents (3,) in metres; category: the category mapping name (``""`` if unknown)."""

    index: int
    region: int
    category_index: int
    category: str
    mpcat40: str
    center: np.ndarray
    axes: np.ndarray
    half_extents: np.ndarray


@dataclass(frozen=True)
class MPHouse:
    name: str
    levels: list[Level]
    regions: list[MPRegion]
    portals: list[MPPortal]
    categories: dict[int, MPCategory]
    objects: list[MPObject]


def _floats(fields: list[str], start: int, n: int, where: str) -> np.ndarray:
    if len(fields) < start + n:
        raise InputError(f"{where}: {fields[0]} record has {len(fields)} fields, expected at least {start + n}")
    try:
        return np.array([float(x) for x in fields[start : start + n]], np.float64)
    except ValueError:
        raise InputError(f"{where}: expected {n} numbers from field {start}") from None


def _name(text: str) -> str:
    return text.replace("#", " ").strip() if text != "-" else ""


def read_house(path: str | Path) -> MPHouse:
    """Parse a ``.house`` file. ``InputError`` (naming the file and line) when it is missing,
    not ``ASCII 1.1``, or a record is short or malformed."""
    path = Path(path)
    if not path.is_file():
        raise InputError(".house file not found", path)
    lines = path.read_text(errors="replace").splitlines()
    if not lines or lines[0].strip() != "ASCII 1.1":
        raise InputError("not a Matterport3D .house file (first line is not 'ASCII 1.1')", path)
    name = ""
    levels: list[Level] = []
    raw_regions: list[tuple[int, int, str, np.ndarray, np.ndarray, float]] = []
    portals: list[MPPortal] = []
    surface_region: dict[int, int] = {}
    surface_vertices: dict[int, list[tuple[float, float]]] = {}
    categories: dict[int, MPCategory] = {}
    raw_objects: list[tuple[int, int, int, np.ndarray]] = []
    seen_surfaces = False
    for lineno, line in enumerate(lines[1:], start=2):
        f = line.split()
        if not f:
            continue
        kind, where = f[0], f"line {lineno}"
        try:
            if kind == "H":
                name = f[1]
            elif kind == "L":
                bb = _floats(f, 7, 6, where)
                levels.append(Level(int(f[1]), float(bb[2]), float(bb[5])))
            elif kind == "R":
                center, bb = _floats(f, 6, 3, where), _floats(f, 9, 6, where)
                height = float(f[15]) if len(f) > 15 else 0.0
                raw_regions.append((int(f[1]), int(f[2]), f[5], center, bb, height))
            elif kind == "P" and not seen_surfaces:
                portals.append(MPPortal(int(f[1]), int(f[2]), int(f[3]), _name(f[4]), _floats(f, 5, 6, where)))
            elif kind == "S":
                seen_surfaces = True
                surface_region[int(f[1])] = int(f[2])
            elif kind == "V":
                seen_surfaces = True
                p = _floats(f, 4, 3, where)
                surface_vertices.setdefault(int(f[2]), []).append((p[0], p[1]))
            elif kind == "C":
                categories[int(f[1])] = MPCategory(int(f[1]), int(f[2]), _name(f[3]), int(f[4]), _name(f[5]))
            elif kind == "O":
                raw_objects.append((int(f[1]), int(f[2]), int(f[3]), _floats(f, 4, 12, where)))
        except (IndexError, ValueError):
            raise InputError(f"{where}: malformed {kind} record", path) from None
        except InputError as exc:
            raise InputError(str(exc), path) from None
    if not name:
        raise InputError("no H (header) record", path)
    outlines: dict[int, list[Polygon]] = {}
    for s, verts in surface_vertices.items():
        if s in surface_region and len(verts) >= 3:
            poly = Polygon(verts)
            poly = poly if poly.is_valid else poly.buffer(0)
            if not poly.is_empty:
                outlines.setdefault(surface_region[s], []).append(poly)
    regions = []
    for idx, lvl, code, center, bb, height in raw_regions:
        polys = outlines.get(idx)
        poly = None
        if polys:
            u = unary_union(polys)
            poly = u if u.geom_type == "Polygon" else max(getattr(u, "geoms", [u]), key=lambda g: g.area)
        if height <= 0:
            height = float(bb[5] - center[2])
        regions.append(MPRegion(idx, lvl, code, label_from_mp3d_code(code), center, bb, height, poly))
    objects = []
    for idx, region, cat, v in raw_objects:
        a0, a1 = v[3:6], v[6:9]
        axes = np.stack([a0, a1, np.cross(a0, a1)], axis=1)
        c = categories.get(cat)
        objects.append(MPObject(idx, region, cat, c.name if c else "", c.mpcat40 if c else "", v[0:3], axes, v[9:12]))
    return MPHouse(name, levels, regions, portals, categories, objects)


def rooms_from_house(house: MPHouse, *, embedder) -> list:
    """``RoomObjects`` of every region with an outline, objects captioned by their annotated
    category names (structure classes such as wall/floor/ceiling left out: NON_OBJECT_MPCAT40),
    embedded with ``embedder``. Regions of non-room codes keep the label ``unlabeled``."""
    from questmaps.label.data import RoomObjects

    by_region: dict[int, list[MPObject]] = {}
    for o in house.objects:
        if o.mpcat40 not in NON_OBJECT_MPCAT40 and o.category:
            by_region.setdefault(o.region, []).append(o)
    out = []
    for r in house.regions:
        if r.polygon is None:
            continue
        objs = by_region.get(r.index, [])
        captions = tuple(o.category for o in objs)
        emb = embedder.encode(list(captions)) if captions else np.zeros((0, embedder.dim), np.float32)
        cents = np.array([o.center for o in objs], np.float32).reshape(-1, 3)
        out.append(RoomObjects(f"{house.name}/{r.index}", r.label, captions, emb, cents, float(r.polygon.area)))
    return out
