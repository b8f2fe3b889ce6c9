"""Building footprints in a local, axis-aligned frame: rectangle, L, T and U shapes.

A footprint is a union of rectangular wings (the main wing along +x, arms on its +y side), and,
for curved-wall houses, an optional circular bay (a circular segment bulging out of one exterior
side). Its outline is the outer face of the exterior walls. Sides stay within 6-25 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon, box

MIN_SIDE, MAX_SIDE = 6.0, 25.0
MIN_ARM = 3.0  # m, the narrowest arm that still holds rooms


@dataclass(frozen=True)
class Footprint:
    """wings: rectangles (main wing first); bay: circular segment added to a wing, or None.
    polygon: the union (outer face of the exterior walls), local frame, metres."""

    shape: str
    wings: tuple[Polygon, ...]
    bay: Polygon | None
    polygon: Polygon


def _arc_segment(p0: np.ndarray, p1: np.ndarray, outward: np.ndarray, sagitta: float) -> Polygon:
    """The circular segment over chord p0-p1 bulging ``sagitta`` m along ``outward``."""
    half = np.linalg.norm(p1 - p0) / 2
    radius = (half**2 + sagitta**2) / (2 * sagitta)
    center = (p0 + p1) / 2 - outward * (radius - sagitta)
    a0 = np.arctan2(*(p0 - center)[::-1])
    a1 = np.arctan2(*(p1 - center)[::-1])
    if (a1 - a0) % (2 * np.pi) > np.pi:
        a0, a1 = a1, a0
    sweep = (a1 - a0) % (2 * np.pi)
    n = max(8, int(np.ceil(sweep * radius / 0.25)))  # ~0.25 m chords along the arc
    t = a0 + np.linspace(0.0, sweep, n + 1)
    arc = center + radius * np.stack([np.cos(t), np.sin(t)], axis=1)
    return Polygon(arc).buffer(0)


def make_footprint(*, shape: str, area: float, bay: bool, rng: np.random.Generator,
                   chamfer: bool = False, min_length: float = MIN_SIDE) -> Footprint:
    """A footprint of roughly ``area`` m^2 (gross, walls included) with the given shape.

    shape: "rect" | "L" | "T" | "U". bay: add a circular bay to one exterior side.
    chamfer: cut one outer corner of the main wing with an angled wall (30-60 degrees).
    min_length: the main wing is at least this long (m), e.g. to hold a straight staircase.
    """
    aspect = rng.uniform(1.0, 2.0)
    arm_w = {"rect": 0.0, "L": rng.uniform(0.35, 0.6), "T": rng.uniform(0.3, 0.5),
             "U": rng.uniform(0.2, 0.33)}[shape]
    arm_d = rng.uniform(0.45, 1.0)
    arms = {"rect": 0, "L": 1, "T": 1, "U": 2}[shape]
    # Main wing Lx x Ly, arms (arm_w Lx) x (arm_d Ly); solve the scale from the area.
    unit = aspect * 1.0 + arms * (arm_w * aspect) * arm_d
    ly = np.sqrt(area / unit)
    lx = aspect * ly
    ax, ay = arm_w * lx, arm_d * ly
    # Keep sides within range and arms wide enough for rooms.
    lx = float(np.clip(lx, min(max(MIN_SIDE, min_length), MAX_SIDE), MAX_SIDE))
    ly = float(np.clip(ly, MIN_SIDE if arms == 0 else MIN_ARM + 1.0, MAX_SIDE - (ay if arms else 0)))
    if arms:
        ax = float(np.clip(ax, MIN_ARM, lx / (arms + 0.5)))
        ay = float(np.clip(ay, MIN_ARM, MAX_SIDE - ly))
        if ly + ay < MIN_SIDE:
            ay = MIN_SIDE - ly
    wings = [box(0.0, 0.0, lx, ly)]
    if shape == "L":
        x0 = 0.0 if rng.random() < 0.5 else lx - ax
        wings.append(box(x0, ly, x0 + ax, ly + ay))
    elif shape == "T":
        x0 = rng.uniform(0.25, 0.75) * (lx - ax)
        wings.append(box(x0, ly, x0 + ax, ly + ay))
    elif shape == "U":
        wings.append(box(0.0, ly, ax, ly + ay))
        wings.append(box(lx - ax, ly, lx, ly + ay))
    outline = shapely.union_all(wings)
    bay_poly = None
    if bay:
        # A bay on a random exterior side of a wing that is free (not shared with another wing).
        sides = []
        for w in wings:
            x0, y0, x1, y1 = w.bounds
            for p0, p1, out in (((x0, y0), (x1, y0), (0, -1)), ((x1, y0), (x1, y1), (1, 0)),
                                ((x1, y1), (x0, y1), (0, 1)), ((x0, y1), (x0, y0), (-1, 0))):
                p0a, p1a, outa = np.array(p0), np.array(p1), np.array(out, float)
                mid = (p0a + p1a) / 2 + outa * 0.05
                if not outline.contains(shapely.Point(mid)) and np.linalg.norm(p1a - p0a) >= 3.0:
                    sides.append((p0a, p1a, outa))
        p0, p1, out = sides[int(rng.integers(len(sides)))]
        length = np.linalg.norm(p1 - p0)
        chord = rng.uniform(0.5, 1.0) * length
        start = p0 + (p1 - p0) / length * rng.uniform(0.0, length - chord)
        end = start + (p1 - p0) / length * chord
        bay_poly = _arc_segment(start, end, out, rng.uniform(0.12, 0.4) * chord)
        outline = shapely.union_all([outline, bay_poly])
    if chamfer:
        x0, y0, x1, y1 = wings[0].bounds
        corners = [(x0, y0, 1, 1), (x1, y0, -1, 1)]
        if shape == "rect":
            corners += [(x1, y1, -1, -1), (x0, y1, 1, -1)]
        cx, cy, sx, sy = corners[int(rng.integers(len(corners)))]
        leg = min(x1 - x0, y1 - y0) * 0.3
        a = rng.uniform(1.0, max(leg, 1.2))
        b = a * np.tan(np.radians(rng.uniform(30.0, 60.0)))
        b = min(b, leg * 1.5)
        tri = Polygon([(cx, cy), (cx + sx * a, cy), (cx, cy + sy * b)])
        outline = outline.difference(tri)
    outline = shapely.set_precision(outline, 1e-6)
    if outline.geom_type != "Polygon":  # a one-part collection after the union
        outline = max(getattr(outline, "geoms", [outline]), key=lambda g: g.area)
    return Footprint(shape=shape, wings=tuple(wings), bay=bay_poly, polygon=outline)
