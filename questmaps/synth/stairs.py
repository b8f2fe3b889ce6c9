"""Staircase geometry: straight or U-shaped (two flights and a half landing) stairs in a
staircase cell, joining a storey's floor to the next one's (world z metres, local XY frame).

Stair frame: ``origin`` + ``u`` (``StairCell.axis``, the direction the first flight climbs) and
``v`` (``StairCell.normal``, away from the hallway). The first ``ENTRY`` metres along ``u`` are the
entry strip where the doorway from the hallway is; the open shaft over the flights is cut out of
the lower storey's ceiling and the upper storey's floor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from shapely.geometry import Polygon

from questmaps.synth.layout import StairCell

ENTRY = 1.35  # m of landing before the first step (holds the doorway)
TOP = 1.35  # m of landing after a straight flight (holds the upper doorway)
LANDING = 1.1  # m, the half landing of a U-shaped stair


@dataclass(frozen=True)
class Box:
    """An oriented box: centre (3,) world m, yaw about +z (rad), half extents (3,) along u, v, z."""

    center: np.ndarray
    yaw: float
    half: np.ndarray


@dataclass(frozen=True)
class StairGeometry:
    """steps: solid step blocks; railings: guard rails on the upper floor; shaft: XY hole in the
    lower ceiling / upper floor; footprint: XY area of the flights (keep furniture out)."""

    steps: list[Box]
    railings: list[Box]
    shaft: Polygon
    footprint: Polygon


def stair_size(*, kind: str, rise_total: float, tread: float, width: float, wall_t: float,
               riser: float) -> tuple[float, float]:
    """(length along the hallway, width) of a staircase cell for the given stair (centre lines)."""
    n = int(np.ceil(rise_total / riser))
    if kind == "straight":
        return ENTRY + TOP + (n - 1) * tread + wall_t, width + wall_t
    return ENTRY + (n // 2) * tread + LANDING + wall_t, 2 * width + 0.1 + wall_t


def door_zone(cell: StairCell, *, kind: str, upper: bool) -> Polygon:
    """XY region (centre-line frame) where the staircase's doorway may go on a storey."""
    o, u, v = cell.origin, cell.axis, cell.normal
    if upper and kind == "straight":
        a0, a1 = cell.length - TOP, cell.length + 0.5
    else:
        a0, a1 = -0.5, ENTRY
    b0, b1 = -0.5, cell.width + 0.5
    return Polygon([o + u * a0 + v * b0, o + u * a1 + v * b0, o + u * a1 + v * b1, o + u * a0 + v * b1])


def build_stairs(*, cell: StairCell, interior: Polygon, kind: str, z0: float, z1: float,
                 riser: float, width: float) -> StairGeometry | None:
    """Steps from ``z0`` (lower floor) to ``z1`` (upper floor) inside the cell's interior;
    ``width``: flight width (m); a wider cell keeps the rest as floor beside the flights."""
    o, u, v = cell.origin, cell.axis, cell.normal
    pts = np.asarray(interior.exterior.coords) - o
    a0, a1 = float((pts @ u).min()), float((pts @ u).max())
    b0, b1 = float((pts @ v).min()), float((pts @ v).max())
    n = int(np.ceil((z1 - z0) / riser))
    rise = (z1 - z0) / n
    yaw = float(np.arctan2(u[1], u[0]))
    start = a0 + ENTRY

    def box(ua: float, ub: float, va: float, vb: float, za: float, zb: float) -> Box:
        c = o + u * (ua + ub) / 2 + v * (va + vb) / 2
        return Box(np.array([c[0], c[1], (za + zb) / 2]), yaw,
                   np.array([(ub - ua) / 2, (vb - va) / 2, (zb - za) / 2]))

    def rect(ua: float, ub: float, va: float, vb: float) -> Polygon:
        return Polygon([o + u * ua + v * va, o + u * ub + v * va, o + u * ub + v * vb,
                        o + u * ua + v * vb])

    steps, rails = [], []
    if kind == "straight":
        tread = (a1 - a0 - ENTRY - TOP) / (n - 1)
        if not 0.2 <= tread <= 0.36:
            return None
        b1 = min(b1, b0 + width)
        for k in range(1, n):
            steps.append(box(start + (k - 1) * tread, start + k * tread, b0, b1, z0, z0 + k * rise))
        end = start + (n - 1) * tread
        shaft = rect(start, end, b0, b1)
        if not shaft.within(interior.buffer(1e-6)):
            return None
        rails.append(box(start - 0.04, start, b0, b1, z1, z1 + 0.95))
        return StairGeometry(steps, rails, shaft, shaft)
    m = n // 2
    tread = (a1 - a0 - ENTRY - LANDING) / m
    lane = min((b1 - b0 - 0.1) / 2, width)
    b1 = b0 + 2 * lane + 0.1
    if not 0.2 <= tread <= 0.36 or lane < 0.75:
        return None
    # First flight climbs along +u on the hallway side, second returns on the far side.
    for k in range(1, m + 1):
        steps.append(box(start + (k - 1) * tread, start + k * tread, b0, b0 + lane, z0, z0 + k * rise))
    land = start + m * tread
    steps.append(box(land, a1, b0, b1, z0, z0 + (m + 1) * rise))
    k2 = n - m - 1  # steps of the second flight; its last one is flush with the upper floor
    if start + k2 * tread < land - 1e-6:  # even step count: extend the landing on the far lane
        steps.append(box(start + k2 * tread, land, b1 - lane, b1, z0, z0 + (m + 1) * rise))
    for j in range(1, k2 + 1):
        ua = start + (k2 - j) * tread
        steps.append(box(ua, ua + tread, b1 - lane, b1, z0, z0 + (m + 1 + j) * rise))
    shaft = rect(start, a1, b0, b1)
    if not shaft.within(interior.buffer(1e-6)):
        return None
    rails.append(box(start - 0.04, start, b0, b0 + lane + 0.05, z1, z1 + 0.95))
    rails.append(box(start, land, b0 + lane, b0 + lane + 0.1, z0 + rise, z1 + 0.95))
    return StairGeometry(steps, rails, shaft, shaft)
