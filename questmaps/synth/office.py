"""Office floors: corridor spines, bands of rooms along them, cores (local frame, metres).

An office floor is planned around its corridors rather than treemapped like a house. Plans
(``OFFICE_PLANS``):

- ``single_loaded`` / ``double_loaded``: one straight corridor with rooms on one / both sides;
- ``L``, ``T``, ``cross``: corridors that turn or meet at junctions (rooms on both sides);
- ``ring``: a closed corridor round a courtyard (a hole in the floor) or a core of service
  rooms, its outline an irregular polygon of 4-6 sides (as many wall directions); the corridor is
  one hallway room with a hole, as a surveyor draws it (no wall and no doorway cut it);
- ``wings``: a corridor that bends at arbitrary angles (30-75 degrees), 3-4 wall directions,
  sometimes with a side branch at another angle (up to 6).

Every corridor is buffered into a corridor strip (``corridor_w``) and bands of rooms
(``depth``) on its sides; bands are cut at the corridor's bends (along the bisectors) and then
across the corridor into modules of equal width (``module_w``). Runs of modules become rooms:
single offices, meeting rooms (two modules), open-plan offices (three to six), teaching labs
(two or three, ``classroom``), toilets, tea kitchens, copy/server rooms, and a stair/lift core
(``staircase`` + ``utility room``). Labels are from the 23 room types. Polygons are wall centre
lines, as in ``layout``: ``Cell`` polygons tile the footprint (the outer face of the exterior walls).
"""

from __future__ import annotations

import numpy as np
import shapely
import shapely.ops
from shapely import affinity
from shapely.geometry import LineString, Polygon

from questmaps.synth.footprint import Footprint
from questmaps.synth.geom import clean, polygons_of, shared_length
from questmaps.synth.layout import Cell, Skeleton
from questmaps.synth.partition import treemap

OFFICE_PLANS = ("single_loaded", "double_loaded", "L", "T", "cross", "ring", "wings")
PLAN_WEIGHTS = (0.12, 0.24, 0.14, 0.14, 0.08, 0.14, 0.14)
MAX_X, MAX_Y = 80.0, 60.0  # m, the largest floor drawn
_MIN_CELL_M2 = 4.0


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


def _left(u: np.ndarray) -> np.ndarray:
    return np.array([-u[1], u[0]])


def _spines(plan: str, size: float, depth: float, cw: float,
            rng: np.random.Generator) -> tuple[list[np.ndarray], bool]:
    """Corridor centre polylines (each (K, 2)) and whether the first one is a closed ring."""
    reach = cw / 2 + depth
    if plan in ("single_loaded", "double_loaded"):
        return [np.array([[0.0, 0.0], [size, 0.0]])], False
    if plan == "L":
        a = size * rng.uniform(0.55, 0.8)
        b = min(size * rng.uniform(0.4, 0.75), MAX_Y - 2 * reach)
        return [np.array([[0.0, 0.0], [a, 0.0], [a, b]])], False
    if plan in ("T", "cross"):
        xb = size * rng.uniform(0.3, 0.7)
        b = min(size * rng.uniform(0.3, 0.6), (MAX_Y - 2 * reach) / (2 if plan == "cross" else 1))
        lo = -b if plan == "cross" else 0.0
        return [np.array([[0.0, 0.0], [size, 0.0]]), np.array([[xb, lo], [xb, b]])], False
    if plan == "ring":
        n = int(rng.integers(4, 7))
        ang = np.sort(2 * np.pi * (np.arange(n) + rng.uniform(-0.18, 0.18, n)) / n) + rng.uniform(0, 2 * np.pi)
        rad = rng.uniform(0.85, 1.15, n)
        ring = np.c_[np.cos(ang) * rad, np.sin(ang) * rad]
        span = np.ptp(ring, axis=0)
        scale = min(size / span[0], (MAX_Y - 2 * reach) / span[1], (MAX_X - 2 * reach) / span[0])
        return [ring * scale], True
    # wings: 2-3 straight legs turning by 30-75 degrees (alternating or not), maybe a side branch
    legs = int(rng.integers(2, 4))
    heading = 0.0
    pts = [np.zeros(2)]
    for _ in range(legs):
        length = size / legs * rng.uniform(0.8, 1.2)
        pts.append(pts[-1] + length * np.array([np.cos(heading), np.sin(heading)]))
        heading += np.radians(rng.uniform(30.0, 75.0)) * (1 if rng.random() < 0.6 else -1)
    spines = [np.array(pts)]
    if rng.random() < 0.5:
        k = int(rng.integers(1, len(pts) - 1)) if len(pts) > 2 else 0
        u = _unit(pts[k + 1] - pts[k])
        base = pts[k] + u * rng.uniform(0.3, 0.7) * np.linalg.norm(pts[k + 1] - pts[k])
        turn = np.radians(rng.uniform(40.0, 80.0)) * (1 if rng.random() < 0.5 else -1)
        c, s = np.cos(turn), np.sin(turn)
        v = np.array([c * u[0] - s * u[1], s * u[0] + c * u[1]])
        spines.append(np.array([base, base + v * size * rng.uniform(0.25, 0.4)]))
    return spines, False


def _segments(spine: np.ndarray, closed: bool) -> list[tuple[np.ndarray, np.ndarray]]:
    pts = np.vstack([spine, spine[:1]]) if closed else spine
    return [(pts[k], pts[k + 1]) for k in range(len(pts) - 1)]


def _bisector_cuts(spine: np.ndarray, closed: bool, reach: float) -> list[LineString]:
    """Short cut lines through the spine's bends along their bisectors (band pieces per leg)."""
    segs = _segments(spine, closed)
    cuts = []
    pairs = [(segs[k - 1], segs[k]) for k in range(len(segs))] if closed else list(zip(segs, segs[1:]))
    for (a0, a1), (b0, b1) in pairs:
        n = _unit(_left(_unit(a1 - a0)) + _left(_unit(b1 - b0)))
        half = np.dot(n, _left(_unit(a1 - a0)))
        r = (reach + 0.5) / max(half, 0.3)
        cuts.append(LineString([b0 - n * r, b0 + n * r]))
    return cuts


def _split(poly: shapely.Geometry, lines: list[LineString]) -> list[Polygon]:
    """``poly`` cut by all ``lines`` at once (one cut through an annulus leaves it whole)."""
    parts = polygons_of(poly, min_area=0.05)
    if not lines:
        return parts
    cutter = shapely.MultiLineString(lines)
    out = []
    for p in parts:
        out.extend(polygons_of(shapely.ops.split(p, cutter), min_area=0.05) if p.intersects(cutter) else [p])
    return out


def _modules(piece: Polygon, seg: tuple[np.ndarray, np.ndarray], corridor: shapely.Geometry,
             module_w: float) -> list[Polygon]:
    """Cut a band piece across its leg into modules of ``module_w`` along the corridor face."""
    p0, p1 = seg
    u = _unit(p1 - p0)
    face = piece.intersection(corridor.buffer(0.02))
    if face.is_empty:
        return [piece]
    s = np.asarray(shapely.get_coordinates(face)) @ u - p0 @ u
    lo, hi = float(s.min()), float(s.max())
    count = int(np.floor((hi - lo) / module_w))
    if count < 2:
        return [piece]
    step = (hi - lo) / count
    n = _left(u)
    big = 1e3
    out = []
    edges = [-big] + [lo + step * k for k in range(1, count)] + [big]
    for a, b in zip(edges, edges[1:]):
        strip = Polygon([p0 + u * a - n * big, p0 + u * b - n * big, p0 + u * b + n * big, p0 + u * a + n * big])
        out.extend(polygons_of(piece.intersection(strip), min_area=0.05))
    return out


_CAPS = {"lobby": 1, "kitchen": 2}


def _rooms_from_modules(mods: list[Polygon], *, rng: np.random.Generator, ground: bool,
                        need_core: bool, counts: dict[str, int]) -> list[Cell]:
    """Runs of modules (in corridor order) to labelled rooms; ``counts`` (updated) caps lobbies
    and kitchens per floor."""
    out: list[Cell] = []
    k = 0
    core_at = int(rng.integers(len(mods))) if need_core and len(mods) >= 3 else -1
    while k < len(mods):
        left = len(mods) - k
        if k == core_at or (core_at >= 0 and k < core_at < k + 6):
            if k < core_at:  # fill up to the core with single offices
                out.append(Cell("office", mods[k]))
                k += 1
                continue
            out.append(Cell("staircase", mods[k]))
            if left >= 2:
                out.append(Cell("utility room", mods[k + 1]))
            k += 2
            core_at = -1
            continue
        r = rng.random()
        if r < 0.12 and left >= 3:
            n, label = int(rng.integers(3, min(6, left) + 1)), "office"  # open-plan office
        elif r < 0.26 and left >= 2:
            n, label = 2, "conference room"
        elif r < 0.33 and left >= 2:
            n, label = int(rng.integers(2, min(3, left) + 1)), "classroom"  # teaching lab
        elif r < 0.41:
            n, label = 1, "bathroom"
        elif r < 0.45:
            n, label = 1, "kitchen"
        elif r < 0.49:
            n, label = 1, "utility room"
        elif r < 0.52 and ground:
            n, label = min(2, left), "lobby"
        else:
            n, label = 1, "office"
        if counts.get(label, 0) >= _CAPS.get(label, 10**6):
            n, label = 1, "office"
        counts[label] = counts.get(label, 0) + 1
        out.append(Cell(label, shapely.union_all(mods[k:k + n])))
        k += n
    return out


def _merge_small(cells: list[Cell], hallways: list[Polygon]) -> list[Cell] | None:
    """Pieces too small for a room join the neighbour they share most wall with."""
    cells = list(cells)
    while True:
        small = [i for i, c in enumerate(cells)
                 if c.polygon.area < _MIN_CELL_M2 or c.polygon.buffer(-0.8).is_empty]
        if not small:
            return cells
        i = small[0]
        near = [(j, shared_length(cells[i].polygon, c.polygon)) for j, c in enumerate(cells) if j != i]
        j, length = max(near, key=lambda o: o[1], default=(-1, 0.0))
        if length <= 0.5:
            return None
        keep = cells[j].label if cells[j].polygon.area >= cells[i].polygon.area else cells[i].label
        union = shapely.union(cells[i].polygon, cells[j].polygon)
        if union.geom_type != "Polygon":
            return None
        cells[j] = Cell(keep, union)
        del cells[i]


def plan_office(*, plan: str, size_m: float, ground: bool, rng: np.random.Generator,
                courtyard: bool | None = None) -> tuple[Skeleton, list[Cell]] | None:
    """Skeleton (footprint, hallways) and room cells of one office floor; None if it fails.

    plan: one of ``OFFICE_PLANS``; size_m: the floor's long side (m, clipped to 80 x 60 m).
    courtyard: ring plans only, a courtyard (True) or a core of service rooms (False) inside the
    ring (None: drawn).
    """
    if plan not in OFFICE_PLANS:
        raise ValueError(f"unknown office plan {plan!r}")
    cw = float(rng.uniform(1.8, 2.6))
    depth = float(rng.uniform(4.0, 6.5))
    module_w = float(rng.uniform(2.8, 4.2))
    reach = cw / 2 + depth
    size = float(np.clip(size_m, 12.0, MAX_X - 2 * reach))
    spines, closed = _spines(plan, size, depth, cw, rng)
    kw = {"cap_style": "flat", "join_style": "mitre", "mitre_limit": 10.0}
    corridors, bands, inner = [], [], None
    for k, sp in enumerate(spines):
        if k == 0 and closed:
            ring = Polygon(sp)
            corridors.append(ring.buffer(cw / 2, join_style="mitre").difference(ring.buffer(-cw / 2, join_style="mitre")))
            outer = ring.buffer(reach, join_style="mitre").difference(ring.buffer(cw / 2, join_style="mitre"))
            d_in = depth * rng.uniform(0.7, 1.0)
            inner_band = ring.buffer(-cw / 2, join_style="mitre").difference(
                ring.buffer(-cw / 2 - d_in, join_style="mitre"))
            inner = ring.buffer(-cw / 2 - d_in, join_style="mitre")
            if inner.is_empty or inner.buffer(-1.5).is_empty:
                return None
            bands.append((sp, True, [outer, inner_band]))
            continue
        line = LineString(sp)
        corridors.append(line.buffer(cw / 2, **kw))
        sides = [line.buffer(reach, single_sided=True, **kw), line.buffer(-reach, single_sided=True, **kw)]
        sides = [s.difference(line.buffer(cw / 2, **kw)) for s in sides]
        if plan == "single_loaded":
            sides = sides[:1]
        bands.append((sp, False, sides))
    hall = shapely.union_all(corridors)
    taken = hall
    pieces: list[tuple[Polygon, tuple[np.ndarray, np.ndarray]]] = []
    for sp, is_ring, sides in bands:
        cuts = _bisector_cuts(sp, is_ring, reach)
        segs = _segments(sp, is_ring)
        for side in sides:
            side = side.difference(taken)
            for piece in _split(side, cuts):
                c = np.asarray(piece.representative_point().coords[0])
                dist = [LineString([a, b]).distance(shapely.Point(*c)) for a, b in segs]
                pieces.append((piece, segs[int(np.argmin(dist))]))
            taken = shapely.union(taken, side)
    cells: list[Cell] = []
    need_core = True
    counts: dict[str, int] = {}
    for piece, seg in sorted(pieces, key=lambda p: -p[0].area):
        mods = _modules(piece, seg, hall, module_w)
        cells.extend(_rooms_from_modules(mods, rng=rng, ground=ground, need_core=need_core,
                                           counts=counts))
        need_core = need_core and not any(c.label == "staircase" for c in cells)
    footprint_poly = shapely.union_all([hall] + [c.polygon for c in cells])
    if inner is not None:
        if courtyard if courtyard is not None else rng.random() < 0.5:
            footprint_poly = footprint_poly.difference(inner)
        else:
            labels = ["staircase", "utility room", "bathroom", "conference room", "kitchen", "office",
                      "bathroom", "classroom", "office", "conference room"]
            n = int(np.clip(round(inner.area / 25.0), 2, len(labels)))
            areas = list(rng.uniform(0.8, 1.2, n))
            part = treemap(shapely.set_precision(inner, 1e-6), areas, rng=rng)
            if part is None:
                return None
            cells.extend(Cell(lab, p) for lab, p in zip(labels[:n], part))
            footprint_poly = shapely.union(footprint_poly, inner)
    footprint_poly = shapely.set_precision(footprint_poly, 1e-6)
    if footprint_poly.geom_type != "Polygon":
        return None
    hallways = _hall_cells(hall)
    if hallways is None:
        return None
    cells = _merge_small(cells, hallways)
    if cells is None:
        return None
    cleaned = []
    for c in cells:
        poly = clean(shapely.set_precision(c.polygon, 1e-6))
        if poly is None:
            return None
        cleaned.append(Cell(c.label, poly))
    if not any(c.label == "staircase" for c in cleaned) and cleaned:
        k = int(np.argmin([abs(c.polygon.area - 15.0) for c in cleaned]))
        cleaned[k] = Cell("staircase", cleaned[k].polygon)
    # Long side along x, then the size limit (the house's own rotation turns it in the world).
    mrr = np.asarray(shapely.minimum_rotated_rectangle(footprint_poly).exterior.coords)
    e = mrr[1] - mrr[0] if np.linalg.norm(mrr[1] - mrr[0]) >= np.linalg.norm(mrr[2] - mrr[1]) else mrr[2] - mrr[1]
    turn = -float(np.degrees(np.arctan2(e[1], e[0])))

    def fit(g):
        return shapely.set_precision(affinity.rotate(g, turn, origin=(0, 0)), 1e-6)

    footprint_poly = fit(footprint_poly)
    x0, y0, x1, y1 = footprint_poly.bounds
    if x1 - x0 > MAX_X + 0.5 or y1 - y0 > MAX_Y + 0.5 or footprint_poly.geom_type != "Polygon":
        return None
    hallways = [fit(h) for h in hallways]
    cleaned = [Cell(c.label, fit(c.polygon)) for c in cleaned]
    fp = Footprint(shape=f"office_{plan}", wings=(footprint_poly,), bay=None, polygon=footprint_poly)
    hall_cells = [Cell("hallway", h) for h in hallways]
    return Skeleton(footprint=fp, hallways=tuple(hallways), stair=None, regions=()), hall_cells + cleaned


def _hall_cells(hall: shapely.Geometry) -> list[Polygon] | None:
    """The corridor as one hallway room (a ring: a room with a hole, as a surveyor draws it)."""
    parts = [clean(shapely.set_precision(p, 1e-6)) for p in polygons_of(hall)]
    if not parts or any(p is None for p in parts):
        return None
    return parts


def draw_office_style(*, rng: np.random.Generator, given: dict, heldout: set[str]) -> dict:
    """The office-floor keys of a style: ``office_plan`` (avoiding held-out ``<plan>_office``
    tokens unless given) and ``floor_m`` (the floor's long side, 20-80 m)."""
    names = [p for p in OFFICE_PLANS if f"{p}_office" not in heldout]
    if not names and "office_plan" not in given:
        raise ValueError("heldout_styles exclude every office plan")
    w = np.array([PLAN_WEIGHTS[OFFICE_PLANS.index(p)] for p in names] or [1.0])
    plan = names[int(rng.choice(len(names), p=w / w.sum()))] if names else OFFICE_PLANS[0]
    size = float(rng.uniform(20.0, 80.0))
    return {"office_plan": given.get("office_plan", plan), "floor_m": float(given.get("floor_m", size))}
