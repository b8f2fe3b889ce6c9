"""Furnish one room: draw object categories from the co-occurrence table, sizes from the size table,
and place oriented boxes without overlap (priors: ``questmaps.synth.priors``).

Placement order: floor covers (rugs) first, then floor objects with the objects they relate to
before their dependents (sofa -> coffee table -> armchair), then objects standing on others
(television on a tv stand), then wall-hung objects (pictures). Each object tries a few batches of
random candidate poses, checked vectorised: inside the room, clear of the keep-out regions, and no
3D box overlap with what is placed (floor covers excepted: furniture stands on them and is raised
by their thickness). An object that finds no pose is left out, as in a real, crowded room.

Furniture on the floor also keeps the room usable (``_Access``): the floor a person can stand on
(the room shrunk by half a shoulder width, minus the footprint of every object down to the
floor, a curtain included, grown by the same) keeps one main piece, and a new floor object may
not cut that piece off from a doorway's keep-out area or from any floor object (the new one
included) it reached before: each stays within arm's reach of it. A shower across a narrow bathroom, walling its vanity off from the
door, is refused and tried elsewhere. A room too small to walk in at all is furnished as before.

Box frame of every returned object (``ObjectGT.rotation`` columns): axis 0 along the wall it
stands against (its width), axis 1 pointing away from that wall into the room (its front), axis 2
up. Free-standing objects face a random direction, mostly aligned with the room's main axis.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from questmaps.errors import InputError
from questmaps.scene import ObjectGT
from questmaps.synth.priors import Relation, object_relations, object_sizes, room_furniture

_BATCHES = (12, 48)  # candidate poses per try: a small batch first (most objects fit at once)
_EPS = 1e-4  # m; boxes touching within this are not overlapping
_WALL_GAP = (0.005, 0.05)  # m between a wall and an object against it
_CEILING_GAP = 0.02  # m kept free under the ceiling
_PERSON_HALF_M = 0.25  # half a person's shoulder width: walkways are at least twice this
_REACH_M = 0.6  # m from where a person stands to what they can reach (a door, an object)
_LOW_M = 0.35  # an object hanging or standing lower than this above the floor is walked round
_ACCESS_TRIES = 8  # valid candidate poses tested for access per batch, in order


def sample_categories(*, label: str, rng: np.random.Generator) -> list[str]:
    """Object categories (with repeats) for one room of type ``label``, before placement.

    Each row of ``furniture.csv`` for the room type is present with ``p_present``; a present row
    gives ``1 + Poisson(mean_count - 1)`` instances. Cheap: use it for large category-only sets.
    """
    table = room_furniture()
    if label not in table:
        raise InputError(f"unknown room label {label!r} (expected one of the 23 room types)")
    rows = table[label]
    present = rng.random(len(rows)) < np.array([r.p_present for r in rows])
    out: list[str] = []
    for row, keep in zip(rows, present):
        if keep:
            out.extend([row.category] * (1 + int(rng.poisson(row.mean_count - 1.0))))
    return out


def _depth(category: str, seen: tuple[str, ...] = ()) -> int:
    """How many ``near`` links lead from ``category`` to a free object (targets place first)."""
    near = [r.target for r in object_relations().get(category, ()) if r.relation == "near"]
    if not near or category in seen:
        return 0
    return 1 + max(_depth(t, seen + (category,)) for t in near if t is not None)


def _rank(category: str) -> tuple[int, int, float]:
    rels = {r.relation for r in object_relations().get(category, ())}
    size = object_sizes()[category]
    if "cover" in rels:
        stage = 0
    elif object_sizes()[category].on_floor:
        stage = 1
    elif "on" in rels:
        stage = 2
    else:
        stage = 3
    return stage, _depth(category), -size.w[1] * size.d[1]


class _Room:
    """The room geometry placement needs: prepared polygon, wall edges, main axis."""

    def __init__(self, polygon: Polygon, keepout: list[Polygon] | None):
        poly = orient(Polygon(polygon.exterior.coords, [r.coords for r in polygon.interiors]), 1.0)
        shapely.prepare(poly)
        self.poly = poly
        ring = np.asarray(poly.exterior.coords)[:, :2]
        vec = ring[1:] - ring[:-1]
        length = np.hypot(vec[:, 0], vec[:, 1])
        keep = length > 0.05
        self.p0 = ring[:-1][keep]
        self.length = length[keep]
        self.dir = vec[keep] / self.length[:, None]
        self.normal = np.stack([-self.dir[:, 1], self.dir[:, 0]], axis=1)  # inward for CCW
        self.cum_length = np.cumsum(self.length)
        longest = self.dir[int(np.argmax(self.length))]
        self.main_yaw = float(np.arctan2(longest[1], longest[0]))
        self.bounds = np.asarray(poly.bounds)
        ko = [k for k in (keepout or []) if k is not None and not k.is_empty]
        self.keepout = shapely.union_all(ko) if ko else None
        if self.keepout is not None:
            shapely.prepare(self.keepout)


class _Placed:
    """Boxes placed so far; ``poly`` holds each XY footprint for the overlap tests."""

    def __init__(self) -> None:
        self.center: list[np.ndarray] = []  # (2,) xy
        self.yaw: list[float] = []
        self.half: list[np.ndarray] = []  # (3,) half extents
        self.z0: list[float] = []
        self.category: list[str] = []
        self.cover: list[bool] = []
        self.dependents: list[int] = []
        self.poly: list[shapely.Geometry] = []
        self.standing: list[bool] = []  # stands on the floor (or a rug): walkways go round it

    def indices(self, category: str) -> list[int]:
        return [i for i, c in enumerate(self.category) if c == category]


def standing_floor(polygon: Polygon) -> shapely.Geometry:
    """Where a person's centre can be in a room: ``polygon`` shrunk by half a shoulder width."""
    return polygon.buffer(-_PERSON_HALF_M)


def walkway(floor: shapely.Geometry, feet: list) -> shapely.Geometry | None:
    """The largest piece of ``floor`` (:func:`standing_floor`) a person can stand on with the
    footprints ``feet`` in the room (each grown by half a shoulder width); None when none is left."""
    free = floor
    if feet:
        free = free.difference(shapely.union_all(feet).buffer(_PERSON_HALF_M, quad_segs=4))
    parts = [g for g in shapely.get_parts(free) if g.area > 0]
    return max(parts, key=lambda g: g.area) if parts else None


def _within_reach(main: shapely.Geometry | None, areas: list) -> list[bool]:
    if main is None:
        return [False] * len(areas)
    return [bool(d <= _REACH_M) for d in shapely.distance(main, np.array(areas, dtype=object))] if areas else []


def walked_round(o: ObjectGT, floor_z: float) -> bool:
    """Whether a person walks round ``o``: it comes down to within 0.35 m of the floor at
    ``floor_z`` (a curtain does), is no floor cover and stands on no other object."""
    rels = {r.relation for r in object_relations().get(o.category, ())}
    bottom = float(o.center[2] - o.half_extents[2])
    return "cover" not in rels and rels != {"on"} and bottom - floor_z < _LOW_M


def out_of_reach(polygon: Polygon, objects: list[ObjectGT], *, floor_z: float = 0.0,
                 keepout: list[Polygon] | None = None) -> tuple[list[int], list[int]]:
    """Indices of the ``objects`` of a furnished room (:func:`walked_round` ones only) whose
    footprint lies farther than arm's reach (0.6 m) from the room's :func:`walkway`, and of the
    ``keepout`` areas (doorways) that do; ([], []) for a room too small to walk in."""
    floor = standing_floor(polygon)
    if floor.is_empty:
        return [], []
    idx = [i for i, o in enumerate(objects) if walked_round(o, floor_z)]
    feet = [_footprint_of(objects[i]) for i in idx]
    main = walkway(floor, feet)
    doors = list(keepout or [])
    return ([i for i, ok in zip(idx, _within_reach(main, feet)) if not ok],
            [j for j, ok in enumerate(_within_reach(main, doors)) if not ok])


def _footprint_of(o: ObjectGT) -> Polygon:
    c, s = float(o.rotation[0, 0]), float(o.rotation[1, 0])
    yaw = np.array([np.arctan2(s, c)])
    return Polygon(_corners(np.asarray(o.center, float)[None, :2], yaw, np.array([o.half_extents[0]]),
                            np.array([o.half_extents[1]]))[0])


class _Access:
    """Whether a new floor object keeps the room walkable (see the module doc)."""

    def __init__(self, room: _Room):
        self.doors = [] if room.keepout is None else list(shapely.get_parts(room.keepout))
        self.floor = standing_floor(room.poly)
        self._before: tuple[int, list[bool], list[bool]] | None = None

    def _main(self, feet: list) -> shapely.Geometry | None:
        return walkway(self.floor, feet)

    def _reached(self, main: shapely.Geometry | None, feet: list) -> tuple[list[bool], list[bool]]:
        return _within_reach(main, self.doors), _within_reach(main, feet)

    def first_clear(self, placed: _Placed, boxes: np.ndarray) -> int | None:
        """Index of the first of ``boxes`` (candidate footprints, in order) that keeps access;
        None when none does."""
        if self.floor.is_empty:
            return 0  # too small to walk in: nothing to keep
        feet = [p for p, st in zip(placed.poly, placed.standing) if st]
        if self._before is None or self._before[0] != len(placed.poly):
            doors_ok, feet_ok = self._reached(self._main(feet), feet)
            self._before = (len(placed.poly), doors_ok, feet_ok)
        _, doors_ok, feet_ok = self._before
        for k, box in enumerate(boxes):
            main = self._main(feet + [box])
            if main is None:
                continue
            doors_now, feet_now = self._reached(main, feet + [box])
            if not feet_now[-1]:
                continue
            if all(now or not was for was, now in zip(doors_ok + feet_ok, doors_now + feet_now[:-1])):
                return k
        return None


def _axes(yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """The box's u (axis 0) and v (axis 1) directions in XY for one yaw (rad)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([c, s]), np.array([-s, c])


def _corners(center: np.ndarray, yaw: np.ndarray, hw: np.ndarray, hd: np.ndarray) -> np.ndarray:
    """(N, 4, 2) box corners, counter-clockwise, from centres (N, 2), yaws, half sizes (N,)."""
    c, s = np.cos(yaw), np.sin(yaw)
    u = np.stack([c * hw, s * hw], axis=1)
    v = np.stack([-s * hd, c * hd], axis=1)
    return np.stack([center - u - v, center + u - v, center + u + v, center - u + v], axis=1)


def _choose_relation(category: str, placed: _Placed, rng: np.random.Generator) -> Relation | None:
    """One available placement alternative, drawn by weight; None when nothing is available."""
    rels = object_relations().get(category, ())
    if not rels:
        return Relation(category, "floor", None, 1.0, "any", (0.0, 0.0), (0.0, 0.0))
    present = set(placed.category)
    ok = [r for r in rels if r.target is None or r.target in present]
    if not ok:
        if object_sizes()[category].on_floor:
            return Relation(category, "floor", None, 1.0, "any", (0.0, 0.0), (0.0, 0.0))
        return None
    if len(ok) == 1:
        return ok[0]
    cum = np.cumsum([r.weight for r in ok])
    return ok[min(int(np.searchsorted(cum, rng.random() * cum[-1], side="right")), len(ok) - 1)]


def _wall_poses(room: _Room, w: np.ndarray, d: np.ndarray, rng: np.random.Generator):
    """Centres and yaws of boxes with their back against a wall edge; valid mask for fits."""
    n = len(w)
    e = np.minimum(np.searchsorted(room.cum_length, rng.random(n) * room.cum_length[-1],
                                   side="right"), len(room.length) - 1)
    length = room.length[e]
    t = w / 2 + rng.random(n) * np.maximum(length - w, 0.0)
    gap = rng.uniform(*_WALL_GAP, size=n)
    center = room.p0[e] + room.dir[e] * t[:, None] + room.normal[e] * (d / 2 + gap)[:, None]
    yaw = np.arctan2(room.dir[e, 1], room.dir[e, 0])
    return center, yaw, length >= w


def _free_poses(room: _Room, n: int, rng: np.random.Generator):
    lo, hi = room.bounds[:2], room.bounds[2:]
    center = lo + rng.random((n, 2)) * (hi - lo)
    aligned = room.main_yaw + rng.integers(0, 4, size=n) * (np.pi / 2)
    yaw = np.where(rng.random(n) < 0.85, aligned, rng.uniform(-np.pi, np.pi, size=n))
    return center, yaw, np.ones(n, dtype=bool)


def _near_poses(rel: Relation, against_wall: bool, placed: _Placed, w, d, rng):
    """Poses next to the target instance with the fewest dependents (chairs spread over tables)."""
    idx = placed.indices(rel.target or "")
    counts = np.array([placed.dependents[i] for i in idx], dtype=float)
    best = [i for i, c in zip(idx, counts) if c == counts.min()]
    ti = best[int(rng.integers(len(best)))]
    n = len(w)
    tc, tyaw, th = placed.center[ti], placed.yaw[ti], placed.half[ti]
    tu, tv = _axes(tyaw)
    sides = {"front": [(tv, th[1], tu, th[0])],
             "sides": [(tu, th[0], tv, th[1]), (-tu, th[0], tv, th[1])]}
    sides["any"] = sides["front"] + sides["sides"] + [(-tv, th[1], tu, th[0])]
    options = sides[rel.side]
    pick = rng.integers(len(options), size=n)
    s = np.array([options[k][0] for k in pick])
    ext_s = np.array([options[k][1] for k in pick])
    p = np.array([options[k][2] for k in pick])
    ext_p = np.array([options[k][3] for k in pick])
    gap = rng.uniform(*rel.gap, size=n)
    if against_wall and rel.side == "sides":
        # Same wall as the target, back edges flush (nightstand beside a bed).
        center = tc + s * (ext_s + gap + w / 2)[:, None] + tv * (d / 2 - th[1])[:, None]
        yaw = np.full(n, tyaw)
    else:
        # Facing the target (chair at a table): the object's front (axis 1) points at it.
        slack = np.maximum(ext_p - w / 2, 0.0)
        t = rng.uniform(-1.0, 1.0, size=n) * slack
        center = tc + s * (ext_s + gap + d / 2)[:, None] + p * t[:, None]
        yaw = np.arctan2(-s[:, 1], -s[:, 0]) - np.pi / 2
    return center, yaw, np.ones(n, dtype=bool), ti


def _on_poses(rel: Relation, placed: _Placed, w, d, rng):
    """Poses on top of a random target instance; invalid where the object overhangs it."""
    idx = placed.indices(rel.target or "")
    ti = idx[int(rng.integers(len(idx)))]
    n = len(w)
    tc, tyaw, th = placed.center[ti], placed.yaw[ti], placed.half[ti]
    tu, tv = _axes(tyaw)
    su = np.maximum(th[0] - w / 2, 0.0) * rng.uniform(-1, 1, size=n)
    sv = np.maximum(th[1] - d / 2, 0.0) * rng.uniform(-1, 1, size=n)
    center = tc + tu * su[:, None] + tv * sv[:, None]
    valid = (w <= 2 * th[0] + _EPS) & (d <= 2 * th[1] + _EPS)
    return center, np.full(n, tyaw), valid, ti


def _place_one(category, rel, room, placed, floor_z, ceiling_z, rng, access: _Access | None = None) -> bool:
    """Try to place one instance; returns True when placed (``placed`` is extended). ``access``:
    floor objects must keep the room walkable (``_Access``)."""
    size = object_sizes()[category]
    is_cover = rel.relation == "cover"
    others = [i for i in range(len(placed.category)) if placed.cover[i] == is_cover]
    other_polys = np.array([placed.poly[i] for i in others], dtype=object)
    oz0 = np.array([placed.z0[i] for i in others])
    oz1 = oz0 + np.array([2 * placed.half[i][2] for i in others])
    for n in _BATCHES:
        w = rng.uniform(*size.w, size=n)
        d = rng.uniform(*size.d, size=n)
        h = rng.uniform(*size.h, size=n)
        z0 = np.full(n, floor_z)
        target = -1
        if rel.relation == "near":
            center, yaw, valid, target = _near_poses(rel, size.against_wall, placed, w, d, rng)
        elif rel.relation == "on":
            center, yaw, valid, target = _on_poses(rel, placed, w, d, rng)
            z0[:] = placed.z0[target] + 2 * placed.half[target][2]
        elif rel.relation == "wall" or (rel.relation == "floor" and size.against_wall):
            center, yaw, valid = _wall_poses(room, w, d, rng)
            if rel.relation == "wall":
                z0 = floor_z + rng.uniform(*rel.z, size=n)
        else:
            center, yaw, valid = _free_poses(room, n, rng)
        if ceiling_z is not None:
            h = np.minimum(h, ceiling_z - _CEILING_GAP - z0)
            valid &= h > 0.5 * size.h[0]
        if not valid.any():
            continue
        sel = np.flatnonzero(valid)
        center, yaw, w, d, h, z0 = center[sel], yaw[sel], w[sel], d[sel], h[sel], z0[sel]
        boxes = shapely.polygons(_corners(center, yaw, w / 2, d / 2))
        valid = np.ones(len(sel), dtype=bool)
        if rel.relation != "on":
            valid &= shapely.contains(room.poly, boxes)
            if room.keepout is not None:
                valid &= ~shapely.intersects(room.keepout, boxes)
        if len(others) and valid.any():
            # Shrunk footprints: boxes that only touch do not count as overlapping.
            inner = shapely.polygons(_corners(center, yaw, w / 2 - _EPS, d / 2 - _EPS))
            hit = shapely.intersects(inner[:, None], other_polys[None, :])
            hit &= (z0[:, None] < oz1[None] - _EPS) & (oz0[None] < (z0 + h)[:, None] - _EPS)
            valid &= ~hit.any(axis=1)
        ok = np.flatnonzero(valid)
        if len(ok) == 0:
            continue
        k = int(ok[0])
        walked_round = rel.relation != "on" and not is_cover
        if walked_round and access is not None and z0[k] - floor_z < _LOW_M:
            # a batch's candidates all stand on the floor or all hang higher (the heights of
            # wall-hung objects do not straddle _LOW_M)
            first = access.first_clear(placed, boxes[ok[:_ACCESS_TRIES]])
            if first is None:
                continue
            k = int(ok[first])
        standing = walked_round and z0[k] - floor_z < _LOW_M
        base = float(z0[k])
        covers = [placed.poly[i] for i in range(len(placed.category)) if placed.cover[i]]
        if rel.relation in ("floor", "near") and covers:
            # Furniture stands on the rug under it.
            heights = [2 * placed.half[i][2] for i in range(len(placed.category)) if placed.cover[i]]
            on_rug = shapely.intersects(boxes[k], np.array(covers, dtype=object))
            if on_rug.any():
                base += max(hh for hh, hit_rug in zip(heights, on_rug) if hit_rug)
        placed.center.append(center[k])
        placed.yaw.append(float(yaw[k]))
        placed.half.append(np.array([w[k] / 2, d[k] / 2, h[k] / 2]))
        placed.z0.append(base)
        placed.category.append(category)
        placed.cover.append(is_cover)
        placed.dependents.append(0)
        placed.poly.append(boxes[k])
        placed.standing.append(standing)
        if target >= 0:
            placed.dependents[target] += 1
        return True
    return False


def furnish_room(
    *,
    label: str,
    polygon: Polygon,
    room_id: int,
    level: int,
    floor_z: float,
    rng: np.random.Generator,
    first_object_id: int = 0,
    keepout: list[Polygon] | None = None,
    ceiling_z: float | None = None,
) -> list[ObjectGT]:
    """Furnished boxes for one room.

    label: one of the 23 room types (``questmaps.label.room_types.ROOM_LABELS``).
    polygon: room interior in world XY metres (walls excluded); objects stay inside it.
    floor_z / ceiling_z: floor and (optional) ceiling height in world metres; objects are kept
        below the ceiling when it is given.
    keepout: XY polygons (doorway swing areas, stair runs) no object may touch.
    Returns ObjectGT with ids ``first_object_id, first_object_id + 1, ...``; ``center`` (3,) world
    metres, ``rotation`` (3, 3) with columns (along-wall, into-room front, up), ``half_extents``
    (3,) m. Boxes do not overlap in 3D except furniture standing on a floor cover.
    """
    if polygon is None or polygon.is_empty or not polygon.is_valid or polygon.area <= 0:
        raise InputError(f"room {room_id}: polygon is empty or invalid")
    if polygon.geom_type != "Polygon":
        raise InputError(f"room {room_id}: expected a Polygon, got {polygon.geom_type}")
    categories = sample_categories(label=label, rng=rng)
    categories.sort(key=_rank)  # stable: table order within a rank
    room = _Room(polygon, keepout)
    placed = _Placed()
    access = _Access(room)
    for cat in categories:
        rel = _choose_relation(cat, placed, rng)
        if rel is not None:
            _place_one(cat, rel, room, placed, floor_z, ceiling_z, rng, access)
    out = []
    for i, cat in enumerate(placed.category):
        c, s = np.cos(placed.yaw[i]), np.sin(placed.yaw[i])
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        half = placed.half[i]
        center = np.array([placed.center[i][0], placed.center[i][1], placed.z0[i] + half[2]])
        out.append(ObjectGT(object_id=first_object_id + i, room_id=room_id, level=level,
                            category=cat, center=center, rotation=rot, half_extents=half.copy()))
    return out
