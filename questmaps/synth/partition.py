"""Splitting a region into rooms of target areas (a treemap with straight, angled and arc cuts).

The region is cut in two by a wall whose position is found by bisection so that each side gets the
area its rooms asked for; each side is cut again until one room is left per piece. The cut runs
across the region's longer extent unless the other direction gives better-shaped rooms. Rooms
keep their list order, so rooms listed together end up next to each other. Angled cuts tilt the
wall 10-35 degrees; arc cuts are circular walls (radius 1-2.5x the span). Cuts that would leave a
piece in two parts are replaced by a straight cut.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import Polygon

_BISECT_STEPS = 14
_MIN_WIDTH = 0.9  # m; narrower pieces are rejected (no room is thinner than a closet)


def _halfplane(point: np.ndarray, normal: np.ndarray, size: float) -> Polygon:
    """A big square covering the side of the line (point, direction perp. to normal) ``normal`` points to."""
    t = np.array([-normal[1], normal[0]])
    p = np.asarray(point)
    return Polygon([p - t * size, p + t * size, p + t * size + normal * 2 * size,
                    p - t * size + normal * 2 * size])


def _part(poly: Polygon, kind: str, axis: np.ndarray, offset: float, tilt: float,
          radius: float, size: float) -> Polygon:
    """The piece of ``poly`` on the low side of a cut at ``offset`` along ``axis``."""
    c = np.asarray(poly.centroid.coords[0])
    if kind == "arc":
        # A disk whose rim crosses the axis at ``offset``, plus everything behind its centre: the
        # area grows monotonically with ``offset`` and the wall is an arc across the span.
        center = c + axis * (offset - radius)
        disk = shapely.Point(center).buffer(radius, quad_segs=24)
        return poly.intersection(shapely.union(disk, _halfplane(center, -axis, size)))
    normal = np.array([np.cos(tilt) * axis[0] - np.sin(tilt) * axis[1],
                       np.sin(tilt) * axis[0] + np.cos(tilt) * axis[1]])
    return poly.intersection(_halfplane(c + axis * offset, -normal, size))


def cut(poly: Polygon, *, fraction: float, axis: np.ndarray, kind: str = "line", tilt: float = 0.0,
        radius: float = 0.0) -> tuple[Polygon, Polygon] | None:
    """Cut ``poly`` into (low, high) pieces with ``fraction`` of its area in ``low``.

    axis: unit XY vector the cut is swept along (the wall runs across it); kind: "line" | "arc";
    tilt: rotation of a line cut (rad). None when a piece comes out in several parts or too thin.
    """
    coords = np.asarray(poly.exterior.coords)
    proj = coords @ axis - np.asarray(poly.centroid.coords[0]) @ axis
    lo, hi = float(proj.min()), float(proj.max())
    size = 4.0 * float(np.ptp(coords, axis=0).max()) + 10.0
    if kind == "line" and abs(tilt) > 0:
        span = float(np.ptp(coords @ np.array([-axis[1], axis[0]])))
        lo, hi = lo - span * abs(np.tan(tilt)), hi + span * abs(np.tan(tilt))
    if kind == "arc":
        hi = hi + radius  # the rim reaches the far side only once the centre passes it
    target = fraction * poly.area
    a, b = lo, hi
    for _ in range(_BISECT_STEPS):
        mid = (a + b) / 2
        if _part(poly, kind, axis, mid, tilt, radius, size).area < target:
            a = mid
        else:
            b = mid
    low = _part(poly, kind, axis, (a + b) / 2, tilt, radius, size)
    high = poly.difference(low)
    pieces = []
    for piece in (low, high):
        piece = shapely.set_precision(piece, 1e-6)
        if piece.geom_type != "Polygon" or piece.is_empty:
            return None
        if piece.buffer(-_MIN_WIDTH / 2).is_empty:
            return None
        pieces.append(piece)
    return pieces[0], pieces[1]


def _extent(poly: Polygon, axis: np.ndarray) -> float:
    return float(np.ptp(np.asarray(poly.exterior.coords) @ axis))


def _aspect(length: float, width: float) -> float:
    return max(length / max(width, 1e-6), width / max(length, 1e-6))


def treemap(poly: Polygon, areas: list[float], *, rng: np.random.Generator, angled: float = 0.0,
            arcs: float = 0.0, budget: list[int] | None = None) -> list[Polygon] | None:
    """Split ``poly`` into ``len(areas)`` pieces with areas proportional to ``areas``, in order.

    angled / arcs: probability of each cut being tilted / circular. None when no valid split is
    found within ``budget`` (a one-element list: cuts left for the whole recursion).
    """
    if len(areas) == 1:
        return [poly]
    if budget is None:
        budget = [4 * len(areas)]
    axes = (np.array([1.0, 0.0]), np.array([0.0, 1.0]))
    total = float(sum(areas))
    options = []
    for axis in axes:
        length, width = _extent(poly, axis), _extent(poly, axis[::-1])
        for k in range(1, len(areas)):
            f = sum(areas[:k]) / total
            g1, g2 = areas[:k], areas[k:]
            # Single rooms should be well shaped; groups can still be split further.
            s1 = _aspect(length * f, width) / (1.0 if len(g1) == 1 else 1.0 + len(g1) * 0.5)
            s2 = _aspect(length * (1 - f), width) / (1.0 if len(g2) == 1 else 1.0 + len(g2) * 0.5)
            options.append((max(s1, s2) + rng.uniform(0.0, 0.25), k, f, axis))
    options.sort(key=lambda o: o[0])
    for _, k, f, axis in options[:4]:
        if budget[0] <= 0:
            return None
        budget[0] -= 1
        first, second = areas[:k], areas[k:]
        kind, tilt, radius, flip = "line", 0.0, 0.0, False
        if arcs > 0 and (k == 1 or k == len(areas) - 1) and rng.random() < arcs:
            kind = "arc"
            radius = rng.uniform(1.0, 2.5) * _extent(poly, axis[::-1])
            flip = bool(rng.random() < 0.5)  # bulge either way
        elif angled > 0 and rng.random() < angled:
            tilt = float(rng.choice([-1, 1]) * rng.uniform(np.radians(8), np.radians(25)))
        sweep, frac = (-axis, 1.0 - f) if flip else (axis, f)
        pieces = cut(poly, fraction=frac, axis=sweep, kind=kind, tilt=tilt, radius=radius)
        if pieces is None and (kind != "line" or tilt != 0.0):
            pieces = cut(poly, fraction=frac, axis=sweep)
        if pieces is None:
            continue
        p_first, p_second = (pieces[1], pieces[0]) if flip else pieces
        out_first = treemap(p_first, first, rng=rng, angled=angled, arcs=arcs, budget=budget)
        out_second = treemap(p_second, second, rng=rng, angled=angled, arcs=arcs, budget=budget)
        if out_first is not None and out_second is not None:
            return out_first + out_second
    return None


def convex_parts(poly: Polygon, *, tol: float = 0.02) -> list[Polygon]:
    """Split a mostly rectilinear polygon into convex pieces by axis cuts through reflex corners.

    Curved (many-vertex, convex) sides are kept whole. ``tol``: convexity tolerance (area share).
    """
    if poly.area <= 0 or poly.area >= (1.0 - tol) * poly.convex_hull.area:
        return [poly]
    ring = np.asarray(shapely.geometry.polygon.orient(poly, 1.0).exterior.coords)[:-1]
    prev, nxt = np.roll(ring, 1, axis=0), np.roll(ring, -1, axis=0)
    cross = (ring[:, 0] - prev[:, 0]) * (nxt[:, 1] - ring[:, 1]) - (
        ring[:, 1] - prev[:, 1]) * (nxt[:, 0] - ring[:, 0])
    best = None
    size = 4.0 * float(np.ptp(ring, axis=0).max()) + 10.0
    for i in np.flatnonzero(cross < -1e-9):  # reflex corners of a CCW ring
        for axis in (np.array([1.0, 0.0]), np.array([0.0, 1.0])):
            a = poly.intersection(_halfplane(ring[i], axis, size))
            b = poly.difference(a)
            if a.is_empty or b.is_empty:
                continue
            score = min(a.area, b.area)
            if best is None or score > best[0]:
                best = (score, a, b)
    if best is None:
        return [poly]
    out = []
    for piece in (best[1], best[2]):
        for g in getattr(piece, "geoms", [piece]):
            if g.geom_type == "Polygon" and g.area > 0.01:
                out.extend(convex_parts(shapely.set_precision(g, 1e-6), tol=tol))
    return out
