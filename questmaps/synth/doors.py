"""Doorways, open-plan openings, windows and the front door of one storey (XY metres).

Rooms are connected along a minimum spanning tree of the room-adjacency graph with costs that
encode plausible links (hallways reach everything; closets and bathrooms open off a bedroom or a
hallway and are never passed through; the kitchen opens onto the dining room), plus a few extra
links between public rooms. A link between two public rooms becomes a wide opening without a
lintel with probability ``open_plan``; otherwise it is a door (closed with ``closed_doors``, else
its leaf swung into a room) or, sometimes, a door-width opening under a lintel.
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import numpy as np
import shapely
from shapely.geometry import LineString, Polygon

from questmaps.synth.geom import largest_polygon, rectangle, shared_lines

OPEN_TYPES = frozenset({"living room", "dining room", "kitchen", "family room", "lounge", "lobby",
                        "hallway", "television room", "game room", "bar", "library"})
LEAF_TYPES = frozenset({"closet", "bathroom", "utility room", "laundry room"})
_JAMB = 0.12  # m of wall kept between a doorway and the next wall face
_COST = {
    frozenset({"hallway"}): 0.3, frozenset({"hallway", "staircase"}): 0.2,
    frozenset({"kitchen", "dining room"}): 0.6, frozenset({"living room", "dining room"}): 0.7,
    frozenset({"bedroom", "closet"}): 0.5, frozenset({"bedroom", "bathroom"}): 1.2,
    frozenset({"kitchen", "living room"}): 1.0, frozenset({"lobby", "living room"}): 0.8,
    frozenset({"garage", "kitchen"}): 1.2, frozenset({"garage", "laundry room"}): 1.0,
    frozenset({"kitchen", "laundry room"}): 1.0, frozenset({"bedroom"}): 6.0,
    frozenset({"office", "closet"}): 1.0, frozenset({"spa", "bathroom"}): 1.0,
    frozenset({"gym", "bathroom"}): 1.5,
}


@dataclass(frozen=True)
class Opening:
    """A hole through a wall.

    kind: door_open | door_closed | opening (transitions between two rooms), window, front_door.
    rooms: (i, j) cell indices (i < j) for transitions, (i, -1) for windows and front doors.
    strip: the hole's footprint through the wall (the GT polygon); cutter: the XY region removed
    from the wall solid (``strip`` widened across the wall so it cuts cleanly).
    z0, z1: bottom and top of the hole above the floor (m). center, along: XY centre and unit
    vector along the wall; width: m; has_lintel: wall left above the hole below the ceiling.
    swing: the cell index the open leaf swings into (-1 if none); hinge: +1 / -1, which jamb.
    """

    kind: str
    rooms: tuple[int, int]
    strip: Polygon
    cutter: Polygon
    z0: float
    z1: float
    center: np.ndarray
    along: np.ndarray
    width: float
    has_lintel: bool
    swing: int = -1
    hinge: int = 1
    leaf_angle: float = 0.0


def _cost(a: str, b: str) -> float:
    pair = frozenset({a, b})
    c = _COST.get(pair, 3.0 if (a in OPEN_TYPES and b in OPEN_TYPES) else 2.5)
    if "hallway" in pair and pair != frozenset({"hallway"}):
        c = min(c, 0.4 if not pair & LEAF_TYPES else 0.8)
    if pair & LEAF_TYPES:
        c += 10.0  # paid once by every leaf room; twice when it would be passed through
    return c


def _point_and_tangent(line: LineString, s: float) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(line.interpolate(s).coords[0])
    a = np.asarray(line.interpolate(max(s - 0.05, 0.0)).coords[0])
    b = np.asarray(line.interpolate(min(s + 0.05, line.length)).coords[0])
    t = b - a
    return p, t / max(np.linalg.norm(t), 1e-9)


def _clip(lines: list[LineString], region: Polygon) -> list[LineString]:
    out = []
    for line in lines:
        part = line.intersection(region)
        out.extend(g for g in getattr(part, "geoms", [part]) if g.geom_type == "LineString")
    return sorted(out, key=lambda g: -g.length)


def _door_line(cells: list[Polygon], interiors: list[Polygon], i: int, j: int, wall_t: float,
               zones: dict[int, Polygon]) -> LineString | None:
    """The longest stretch of wall between cells i and j that has both rooms right behind it
    (and lies in the door zone of either, where one is given)."""
    lines = shared_lines(cells[i], cells[j])
    for k in (i, j):
        if lines:
            lines = _clip(lines, interiors[k].buffer(wall_t / 2 + 0.03, join_style="mitre"))
        if k in zones and lines:
            lines = _clip(lines, zones[k])
    return lines[0] if lines else None


def room_graph(*, cells: list[Polygon], interiors: list[Polygon], labels: list[str],
               margin: float, wall_t: float, zones: dict[int, Polygon]) -> nx.Graph:
    """Adjacency of cells whose shared wall can hold a 0.7 m doorway; edge attrs cost, line."""
    g = nx.Graph()
    g.add_nodes_from(range(len(cells)))
    for i in range(len(cells)):
        for j in range(i + 1, len(cells)):
            if not cells[i].buffer(1e-3).intersects(cells[j]):
                continue
            line = _door_line(cells, interiors, i, j, wall_t, zones)
            m = 0.1 if labels[i] == labels[j] == "hallway" else margin
            if line is not None and line.length >= 0.7 + 2 * m:
                g.add_edge(i, j, cost=_cost(labels[i], labels[j]), line=line)
    return g


def _side_room(interiors: list[Polygon], p: np.ndarray, n: np.ndarray, depth: float,
               i: int, j: int) -> tuple[int, int]:
    """(room on the +n side, room on the -n side) of a doorway at p across normal n."""
    probe = shapely.Point(*(p + n * (depth / 2 + 0.15)))
    di, dj = interiors[i].distance(probe), interiors[j].distance(probe)
    return (i, j) if di <= dj else (j, i)


def connect_rooms(*, cells: list[Polygon], interiors: list[Polygon], labels: list[str],
                  walls: Polygon, wall_t: float, margin: float, door_top: float,
                  open_plan: float, closed_doors: float, zones: dict[int, Polygon],
                  rng: np.random.Generator, passage_share: float = 0.0) -> list[Opening] | None:
    """Interior transitions joining every cell; None when some cell cannot be reached.

    passage_share: share of the other links into a hallway (no closet, bathroom, ...) that are
    passages 1.0-2.4 m wide without a lintel (office floors; 0 draws nothing).
    """
    g = room_graph(cells=cells, interiors=interiors, labels=labels, margin=margin, wall_t=wall_t,
                   zones=zones)
    if len(cells) > 1 and not nx.is_connected(g):
        return None
    tree = nx.minimum_spanning_tree(g, weight="cost")
    edges = set(tree.edges())
    for i, j in g.edges():
        if (i, j) in edges or (j, i) in edges:
            continue
        both_open = labels[i] in OPEN_TYPES and labels[j] in OPEN_TYPES
        halls = labels[i] == labels[j] == "hallway"
        to_hall = "hallway" in (labels[i], labels[j]) and not {labels[i], labels[j]} & LEAF_TYPES
        # Extra links make loops: hallway pieces always, public rooms often, rooms off a hallway
        # sometimes get a second door.
        if halls or (both_open and rng.random() < 0.45) or (to_hall and rng.random() < 0.15):
            edges.add((i, j))
    out = []
    for i, j in sorted((min(e), max(e)) for e in edges):
        line = g.edges[i, j]["line"]
        halls = labels[i] == labels[j] == "hallway"
        m = 0.1 if halls else margin
        avail = line.length - 2 * m
        both_open = labels[i] in OPEN_TYPES and labels[j] in OPEN_TYPES
        to_hall = "hallway" in (labels[i], labels[j]) and not {labels[i], labels[j]} & LEAF_TYPES
        if halls or (both_open and rng.random() < open_plan):
            kind, lintel = "opening", False
            width = avail if halls else min(avail, rng.uniform(1.2, 3.5))
        elif passage_share > 0 and to_hall and rng.random() < passage_share:
            kind, lintel = "opening", False
            width = min(avail, rng.uniform(1.0, 2.4))
        else:
            small = bool({labels[i], labels[j]} & LEAF_TYPES)
            width = rng.uniform(0.7, 0.85) if small else (
                rng.uniform(0.75, 0.95) if rng.random() < 0.8 else rng.uniform(0.7, 1.2))
            width = min(width, avail)
            r = rng.random()
            kind = "door_closed" if r < closed_doors else "door_open"
            lintel = True
            if rng.random() < 0.12 and not small:
                kind = "opening"  # a cased opening: lintel, no leaf
        lo = m + width / 2
        hi = max(line.length - m - width / 2, lo)
        if rng.random() < 0.5 and kind != "opening":
            s = lo + rng.uniform(0, 0.3) if rng.random() < 0.5 else hi - rng.uniform(0, 0.3)
            s = float(np.clip(s, lo, hi))
        else:
            s = rng.uniform(lo, hi)
        p, t = _point_and_tangent(line, s)
        cutter = rectangle(p, t, width / 2, wall_t / 2 + 0.08)
        strip = largest_polygon(cutter.intersection(walls))
        if strip is None:
            return None
        n = np.array([-t[1], t[0]])
        plus, minus = _side_room(interiors, p, n, wall_t, i, j)
        swing = -1
        if kind == "door_open":
            into = [k for k in (plus, minus) if labels[k] != "hallway"] or [plus, minus]
            swing = into[int(rng.integers(len(into)))]
        out.append(Opening(kind=kind, rooms=(i, j), strip=strip, cutter=cutter, z0=0.0,
                           z1=door_top if lintel else np.inf, center=p, along=t, width=width,
                           has_lintel=lintel, swing=swing, hinge=int(rng.choice([-1, 1])),
                           leaf_angle=float(rng.uniform(np.radians(60), np.radians(110)))))
    return out


def glass_partitions(*, cells: list[Polygon], interiors: list[Polygon], labels: list[str],
                     doors: list[Opening], wall_t: float, margin: float, height: float, share: float,
                     rng: np.random.Generator) -> list[Opening]:
    """Glass panes in the hallway walls of a ``share`` of the offices, meeting rooms and labs:
    ``window`` openings (no transition) 1.2-4 m long, beside the room's door, from the floor or
    from a 0.9 m sill up to 2.1-2.4 m."""
    out: list[Opening] = []
    for i, label in enumerate(labels):
        if label not in ("office", "conference room", "classroom") or rng.random() >= share:
            continue
        for j, other in enumerate(labels):
            if other != "hallway" or not cells[i].buffer(1e-3).intersects(cells[j]):
                continue
            line = _door_line(cells, interiors, min(i, j), max(i, j), wall_t, {})
            if line is None or line.length < 2.0 + 2 * margin:
                continue
            width = float(min(rng.uniform(1.2, 4.0), line.length - 2 * margin - 0.4))
            s = float(rng.uniform(margin + width / 2, line.length - margin - width / 2))
            p, t = _point_and_tangent(line, s)
            cutter = rectangle(p, t, width / 2, wall_t / 2 + 0.08)
            if any(cutter.buffer(0.25).intersects(d.cutter) for d in doors + out):
                continue
            z0 = 0.0 if rng.random() < 0.5 else 0.9
            z1 = min(float(rng.uniform(2.1, 2.4)), height - 0.1)
            out.append(Opening(kind="window", rooms=(i, -1), strip=rectangle(p, t, width / 2, wall_t / 2),
                               cutter=cutter, z0=z0, z1=z1, center=p, along=t, width=width,
                               has_lintel=True))
            break
    return out


def keepout(op: Opening, *, room: int, interiors: list[Polygon], wall_t: float) -> Polygon:
    """Floor area in ``room`` that must stay free in front of an opening (door swing, passage)."""
    n = np.array([-op.along[1], op.along[0]])
    p = op.center
    depth = max(op.width, 0.6) if op.swing == room else 0.6
    for sign in (1.0, -1.0):
        c = p + sign * n * (wall_t / 2 + depth / 2)
        if interiors[room].distance(shapely.Point(*c)) < depth / 2:
            return rectangle(c, op.along, op.width / 2 + 0.05, depth / 2 + 0.02)
    return rectangle(p, op.along, op.width / 2 + 0.05, depth)


_WINDOW_P = {"closet": 0.0, "bathroom": 0.6, "hallway": 0.35, "staircase": 0.5, "garage": 0.4,
             "utility room": 0.3, "laundry room": 0.5}


def exterior_openings(*, cells: list[Polygon], labels: list[str], outline: Polygon, ext_t: float,
                      sill: float, window_top: float, door_top: float, front_door: bool,
                      taken: list[Polygon], rng: np.random.Generator) -> list[Opening]:
    """Windows (and the front door when ``front_door``) in the exterior walls of each cell."""
    out: list[Opening] = []
    used = list(taken)
    margin = ext_t + 0.3
    ring = outline.exterior

    def add(i: int, line: LineString, s: float, width: float, kind: str, z0: float, z1: float):
        p, t = _point_and_tangent(line, s)
        n = np.array([-t[1], t[0]])
        if not outline.contains(shapely.Point(*(p + n * 0.05))):
            n = -n
        c = p + n * ext_t / 2
        cutter = rectangle(c, t, width / 2, ext_t / 2 + 0.08)
        if any(cutter.buffer(0.2).intersects(u) for u in used):
            return
        used.append(cutter)
        strip = rectangle(c, t, width / 2, ext_t / 2)
        out.append(Opening(kind=kind, rooms=(i, -1), strip=strip, cutter=cutter, z0=z0, z1=z1,
                           center=c, along=t, width=width, has_lintel=True))

    lines = {i: [g for g in shared_lines(cells[i], ring) if g.length >= 1.2 + 2 * margin]
             for i in range(len(cells))}
    if front_door:
        hosts = [i for i in range(len(cells)) if lines[i] and labels[i] in
                 ("lobby", "hallway", "living room", "kitchen", "family room")]
        if hosts:
            i = hosts[int(rng.integers(len(hosts)))]
            line = lines[i][0]
            w = rng.uniform(0.85, 1.0)
            add(i, line, rng.uniform(margin + w / 2, line.length - margin - w / 2), w,
                "front_door", 0.0, door_top)
        garages = [i for i in range(len(cells)) if labels[i] == "garage" and lines[i]]
        for i in garages:
            line = lines[i][0]
            w = min(rng.uniform(2.4, 2.8), line.length - 2 * margin)
            if w > 2.0:
                add(i, line, line.length / 2, w, "front_door", 0.0, door_top + 0.1)
    for i, label in enumerate(labels):
        if rng.random() >= _WINDOW_P.get(label, 0.9):
            continue
        low = sill + (0.4 if label == "bathroom" else 0.0)
        for line in lines[i]:
            count = max(1, round(line.length / rng.uniform(2.5, 5.0)))
            for k in range(count):
                w = rng.uniform(0.5, 0.9) if label == "bathroom" else rng.uniform(0.6, 1.8)
                seg = line.length / count
                w = min(w, seg - 2 * margin)
                if w < 0.4:
                    continue
                s = seg * (k + 0.5) + rng.uniform(-0.15, 0.15) * max(seg - w - 2 * margin, 0)
                add(i, line, s, w, "window", low, window_top)
    return out
