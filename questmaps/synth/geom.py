"""Small 2D helpers for plan geometry (shapely, world or local XY metres)."""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon


def polygons_of(geom: shapely.Geometry, *, min_area: float = 0.01) -> list[Polygon]:
    """The polygon parts of any geometry with area above ``min_area`` (m^2)."""
    parts = getattr(geom, "geoms", [geom])
    return [g for g in parts if g.geom_type == "Polygon" and g.area > min_area]


def largest_polygon(geom: shapely.Geometry) -> Polygon | None:
    parts = polygons_of(geom, min_area=0.0)
    return max(parts, key=lambda g: g.area) if parts else None


def _trim(coords: np.ndarray, tol: float) -> np.ndarray:
    """Drop end segments shorter than ``tol`` (tails left by buffered intersections)."""
    while len(coords) > 2 and np.linalg.norm(coords[1] - coords[0]) < tol:
        coords = coords[1:]
    while len(coords) > 2 and np.linalg.norm(coords[-1] - coords[-2]) < tol:
        coords = coords[:-1]
    return coords


def _split_at_corners(coords: np.ndarray, max_turn_deg: float) -> list[np.ndarray]:
    """Split a polyline where it turns by more than ``max_turn_deg`` (arcs stay whole)."""
    d = np.diff(coords, axis=0)
    ang = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs((np.diff(ang) + np.pi) % (2 * np.pi) - np.pi)
    cuts = np.flatnonzero(turn > np.radians(max_turn_deg)) + 1
    pieces, start = [], 0
    for c in list(cuts) + [len(coords) - 1]:
        if c > start:
            pieces.append(coords[start : c + 1])
        start = c
    return pieces


def shared_lines(a: Polygon, b: shapely.Geometry, *, tol: float = 1e-3,
                 max_turn_deg: float = 25.0) -> list[LineString]:
    """Pieces of ``a``'s boundary that run along ``b`` (within ``tol`` m), longest first, split
    at corners sharper than ``max_turn_deg`` so every piece is a straight or gently curved wall."""
    inter = a.boundary.intersection(b.buffer(tol, quad_segs=2))
    if inter.is_empty:
        return []
    merged = shapely.line_merge(inter) if inter.geom_type != "LineString" else inter
    out = []
    for g in getattr(merged, "geoms", [merged]):
        if g.geom_type != "LineString" or g.length < 4 * tol:
            continue
        coords = _trim(np.asarray(g.coords)[:, :2], 4 * tol)
        line = LineString(coords).simplify(tol / 2)
        for piece in _split_at_corners(np.asarray(line.coords), max_turn_deg):
            if len(piece) >= 2 and LineString(piece).length >= 4 * tol:
                out.append(LineString(piece))
    return sorted(out, key=lambda g: -g.length)


def shared_length(a: Polygon, b: Polygon, *, tol: float = 1e-3) -> float:
    return float(sum(g.length for g in shared_lines(a, b, tol=tol)))


def rectangle(center: np.ndarray, along: np.ndarray, half_w: float, half_d: float) -> Polygon:
    """Rectangle ``2 half_w`` along the unit vector ``along`` by ``2 half_d`` across it."""
    u = np.asarray(along, float)
    v = np.array([-u[1], u[0]])
    c = np.asarray(center, float)
    return Polygon([c - u * half_w - v * half_d, c + u * half_w - v * half_d,
                    c + u * half_w + v * half_d, c - u * half_w + v * half_d])


def clean(poly: shapely.Geometry, *, width: float = 0.01) -> Polygon | None:
    """``poly`` without slivers thinner than ``width`` m (morphological opening, square corners
    kept), snapped to a 1 um grid; its largest part, or None if nothing is left."""
    opened = poly.buffer(-width / 2, join_style="mitre").buffer(width / 2, join_style="mitre")
    return largest_polygon(shapely.set_precision(opened, 1e-6))
