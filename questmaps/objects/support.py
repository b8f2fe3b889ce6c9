"""Thin objects backed onto what they lie against: a picture onto its wall, a rug onto the floor.

The depth frames see the front of an object. For a thick one (a chair, a bed) the box of its points
is the object; for a thin one the points are one surface, a centimetre or two thick with the
depth noise, while the object reaches back to what it hangs on or lies on: a picture, a mirror or
a poster to the wall 2-4 cm behind its face, a rug to the floor under it. A box that thin and
that far out of place shares little volume with the object (a 1.5 cm shift of a 2.5 cm thick
box halves it).

For each box whose thinnest side is under ``max_thickness_m``, the building's scan is read in a
frame around it: the points beside the box (from ``gap_m`` to ``gap_m + ring_m`` outside its other
two sides) within ``reach_m`` of its faces along the thin axis. On the side where those points
make a surface (at least ``min_points`` of them, spread over no more than ``max_spread_m`` across
the thin axis), the box is extended to that surface. A box in the open (nothing that close
behind it, or clutter rather than a surface) is left as it is.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from questmaps.objects.boxes import OrientedBox


def support_depth(box: OrientedBox, points: np.ndarray, *, gap_m: float = 0.03, ring_m: float = 0.15,
                  reach_m: float = 0.1, min_points: int = 20, max_spread_m: float = 0.02,
                  axis: int | None = None) -> tuple[int, float] | None:
    """(side, distance) of the surface behind ``box``'s thinnest side: ``side`` +1 / -1 along that
    axis, ``distance`` from the box's centre (m); None when there is none (see the module doc)."""
    k = int(np.argmin(box.extent)) if axis is None else axis
    others = [i for i in range(3) if i != k]
    rel = (np.asarray(points, np.float64) - box.center) @ box.axes
    half = box.extent / 2
    inner = np.all(np.abs(rel[:, others]) <= half[others] + gap_m, axis=1)
    outer = np.all(np.abs(rel[:, others]) <= half[others] + gap_m + ring_m, axis=1)
    ring = outer & ~inner
    best = None
    for side in (1, -1):
        d = side * rel[ring, k]
        d = d[(d > half[k]) & (d <= half[k] + reach_m)]
        if len(d) < min_points:
            continue
        q25, q50, q75 = np.percentile(d, [25, 50, 75])
        if q75 - q25 > max_spread_m:
            continue
        if best is None or len(d) > best[2]:
            best = (side, float(q50), len(d))
    return None if best is None else (best[0], best[1])


def back_thin_boxes(boxes: list[OrientedBox], points: np.ndarray, *, max_thickness_m: float = 0.05,
                    min_gap_m: float = 0.005, gap_m: float = 0.03, ring_m: float = 0.15,
                    reach_m: float = 0.1, min_points: int = 20,
                    max_spread_m: float = 0.02) -> tuple[list[OrientedBox], int]:
    """``boxes`` with each thin one extended to the surface behind it (see the module doc), and
    how many were. ``points``: the building's scan (float (N, 3), the boxes' frame). A surface
    closer than ``min_gap_m`` behind a box's back face is one the box reaches already; the
    other settings are :func:`support_depth`'s.

    Vectorised over the points: each thin box reads the slab of the scan around itself (one pass
    over the scan's x per thin box)."""
    pts = np.asarray(points)
    thin = [b.extent.min() < max_thickness_m for b in boxes]
    if not any(thin) or len(pts) == 0:
        return list(boxes), 0
    xs = np.ascontiguousarray(pts[:, 0])
    pad = max(gap_m + ring_m, reach_m) + 0.05
    kwargs = dict(gap_m=gap_m, ring_m=ring_m, reach_m=reach_m, min_points=min_points, max_spread_m=max_spread_m)
    out, n = [], 0
    for b, is_thin in zip(boxes, thin):
        if not is_thin:
            out.append(b)
            continue
        k = int(np.argmin(b.extent))
        half = np.abs(b.axes) @ (b.extent / 2) + pad
        lo, hi = b.center - half, b.center + half
        slab = pts[np.flatnonzero((xs >= lo[0]) & (xs <= hi[0]))]
        near = slab[np.all((slab >= lo) & (slab <= hi), axis=1)]
        found = support_depth(b, near, axis=k, **kwargs)
        if found is None:
            out.append(b)
            continue
        side, depth = found
        if depth <= b.extent[k] / 2 + min_gap_m:  # the box reaches it already
            out.append(b)
            continue
        front = -b.extent[k] / 2  # the face towards the room stays where the points put it
        back = depth
        extent = b.extent.copy()
        extent[k] = back - front
        shift = (back + front) / 2
        out.append(replace(b, center=b.center + side * shift * b.axes[:, k], extent=extent))
        n += 1
    return out, n
