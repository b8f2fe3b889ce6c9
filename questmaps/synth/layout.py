"""Floor plans in a local, axis-aligned frame (metres): footprint, hallway spine, staircase, rooms.

A house shares one ``Skeleton`` across its storeys: the footprint, the hallway spine (a corridor
along the main wing, continued into L/T/U arms), the staircase cell (same XY on every storey) and
the regions left between them. Each storey then fills the regions with its own room program
(``program.draw_program``) through ``partition.treemap``. Polygons here are wall centre lines:
room interiors are obtained later by shrinking them by half the wall thickness.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon, box

from questmaps.label.room_types import room_types
from questmaps.synth.footprint import Footprint
from questmaps.synth.geom import clean, largest_polygon, polygons_of, shared_length, shared_lines
from questmaps.synth.partition import convex_parts, treemap
from questmaps.synth.program import ProgramRoom

_MIN_REGION_AREA = 4.0  # m^2; smaller leftovers join a neighbour
_MIN_REGION_WIDTH = 1.6  # m
_SMALL_TYPES = ("closet", "bathroom", "laundry room", "utility room")


@dataclass(frozen=True)
class StairCell:
    """The staircase cell: a rectangle ``length`` along ``axis`` from ``origin``, ``width`` along
    ``normal`` (pointing away from the hallway). The flights start at the ``origin`` end."""

    polygon: Polygon
    origin: np.ndarray
    axis: np.ndarray
    normal: np.ndarray
    length: float
    width: float


@dataclass(frozen=True)
class Skeleton:
    """What all storeys share (local frame): footprint, hallway pieces, staircase, free regions."""

    footprint: Footprint
    hallways: tuple[Polygon, ...]
    stair: StairCell | None
    regions: tuple[Polygon, ...]


@dataclass(frozen=True)
class Cell:
    """One room of a storey plan: label and wall-centre-line polygon (local frame)."""

    label: str
    polygon: Polygon


def _wide_enough(poly: Polygon, width: float) -> bool:
    return not poly.buffer(-width / 2).is_empty


def _corridor(fp: Footprint, *, width: float, rng: np.random.Generator) -> list[Polygon]:
    """Hallway strips: one along the main wing's long axis, one into each arm deep enough."""
    x0, y0, x1, y1 = fp.wings[0].bounds
    lx, ly = x1 - x0, y1 - y0
    arms = fp.wings[1:]
    if ly >= 2 * 2.6 + width:
        yc = float(np.clip(y0 + ly * rng.uniform(0.4, 0.6), y0 + 2.6 + width / 2, y1 - 2.6 - width / 2))
    else:  # single-loaded: along the side the arms hang from, or either side
        yc = y1 - width / 2 if (arms or rng.random() < 0.5) else y0 + width / 2
    e0 = rng.uniform(2.5, 4.0) if (lx > 10 and rng.random() < 0.4) else 0.0
    e1 = rng.uniform(2.5, 4.0) if (lx > 10 and rng.random() < 0.4) else 0.0
    strips_x = []
    for arm in arms:
        ax0, ay0, ax1, ay1 = arm.bounds
        if ay1 - ay0 >= 4.0 and ax1 - ax0 >= width + 2 * 2.2:
            xc = (ax0 + ax1) / 2 + rng.uniform(-0.15, 0.15) * (ax1 - ax0 - width)
            end = ay1 - (rng.uniform(2.5, 3.5) if (ay1 - ay0 > 6.0 and rng.random() < 0.5) else 0.0)
            strips_x.append((xc, end))
    lo = min([x0 + e0] + [xc - width / 2 for xc, _ in strips_x])
    hi = max([x1 - e1] + [xc + width / 2 for xc, _ in strips_x])
    pieces = [box(lo, yc - width / 2, hi, yc + width / 2)]
    for xc, end in strips_x:
        pieces.append(box(xc - width / 2, yc + width / 2, xc + width / 2, end))
    return [p.intersection(fp.polygon) for p in pieces]


def _absorb(regions: list[Polygon], hallways: list[Polygon]) -> tuple[list[Polygon], list[Polygon]]:
    """Merge leftover pieces too small for a room into a hallway or a neighbouring region."""
    regions = sorted(regions, key=lambda r: r.area)
    changed = True
    while changed:
        changed = False
        for i, r in enumerate(regions):
            if r.area >= _MIN_REGION_AREA and _wide_enough(r, _MIN_REGION_WIDTH):
                continue
            others = [(k, shared_length(r, h)) for k, h in enumerate(hallways)]
            k, length = max(others, key=lambda o: o[1], default=(-1, 0.0))
            if length > 0.3:
                hallways[k] = shapely.union(hallways[k], r).buffer(0)
                del regions[i]
                changed = True
                break
            near = [(j, shared_length(r, o)) for j, o in enumerate(regions) if j != i]
            j, length = max(near, key=lambda o: o[1], default=(-1, 0.0))
            if length > 0.3:
                regions[j] = shapely.union(regions[j], r).buffer(0)
                del regions[i]
                changed = True
                break
    return regions, hallways


def _carve_stair(regions: list[Polygon], hall: Polygon, *, length: float, width: float,
                 rng: np.random.Generator) -> tuple[StairCell, list[Polygon]] | None:
    """Cut a length x width staircase from a region next to the hallway, its flights running
    along the hallway or away from it (entry end at the hallway); None if none fits."""
    options = []
    for i, region in enumerate(regions):
        for line in shared_lines(region, hall):
            if len(line.coords) != 2:
                continue
            ends = [np.asarray(line.coords[0]), np.asarray(line.coords[-1])]
            for p0, p1, mode in [(ends[a], ends[1 - a], m) for a in (0, 1) for m in ("along", "across")]:
                along = (p1 - p0) / np.linalg.norm(p1 - p0)
                inward = np.array([-along[1], along[0]])
                if hall.contains(shapely.Point(*(p0 + along * 0.1 + inward * 0.05))):
                    inward = -inward
                depth = max(float(np.ptp(np.asarray(region.exterior.coords) @ inward)), 0.0)
                if mode == "along":
                    run, side, need = along, inward, length
                    w = width if depth >= width + 2.4 else depth
                    if w < width - 1e-6 or line.length < length + 0.2:
                        continue
                    size = (length, w)
                else:
                    run, side, need = inward, along, width
                    ln = length if depth >= length + 2.4 else depth
                    if ln < length - 1e-6 or line.length < width + 0.2:
                        continue
                    size = (ln, width)
                    if run[0] * side[1] - run[1] * side[0] < 0:  # keep a right-handed (run, side) frame
                        p0 = p0 + along * width
                        side = -side
                options.append((i, p0, run, side, size, need))
    for k in rng.permutation(len(options)):
        i, p0, run, side, (ln, w), _ = options[k]
        region = regions[i]
        rect = Polygon([p0, p0 + run * ln, p0 + run * ln + side * w, p0 + side * w])
        if rect.difference(region).area > 1e-3:
            continue
        parts = [q for g in polygons_of(region.difference(rect))
                 for q in convex_parts(shapely.set_precision(g, 1e-6))]
        stair = StairCell(polygon=shapely.set_precision(rect, 1e-6), origin=p0, axis=run,
                          normal=side, length=ln, width=w)
        return stair, [r for j, r in enumerate(regions) if j != i] + parts
    return None


def make_skeleton(*, footprint: Footprint, corridor: bool, corridor_width: float,
                  stair_size: tuple[float, float] | None, split_hallways: bool,
                  rng: np.random.Generator) -> Skeleton | None:
    """The shared plan of a house. stair_size: (length along the hallway, width) or None.
    split_hallways: each hallway strip its own room (else one hallway room)."""
    hallways = _corridor(footprint, width=corridor_width, rng=rng) if corridor else []
    if hallways and not split_hallways:
        hallways = [shapely.union_all(hallways)]
    rest = footprint.polygon.difference(shapely.union_all(hallways)) if hallways else footprint.polygon
    regions = [q for g in polygons_of(rest) for q in convex_parts(shapely.set_precision(g, 1e-6))]
    stair = None
    if stair_size is not None:
        if not hallways:
            return None
        carved = _carve_stair(regions, shapely.union_all(hallways), length=stair_size[0],
                              width=stair_size[1], rng=rng)
        if carved is None:
            return None
        stair, regions = carved
    if hallways:
        regions, hallways = _absorb(regions, hallways)
    else:
        regions, _ = _absorb(regions, [])
    hallways = [clean(h) for h in hallways]
    regions = [clean(r) for r in regions]
    if any(h is None for h in hallways) or any(r is None for r in regions) or not regions:
        return None
    return Skeleton(footprint=footprint, hallways=tuple(hallways), stair=stair,
                    regions=tuple(regions))


def _order_regions(regions: list[Polygon], hallways: tuple[Polygon, ...]) -> list[Polygon]:
    """Regions in a loop around the hallway (one side left to right, the other right to left)."""
    if not hallways:
        return sorted(regions, key=lambda r: (r.centroid.x, r.centroid.y))
    yc = hallways[0].centroid.y
    below = sorted((r for r in regions if r.centroid.y < yc), key=lambda r: r.centroid.x)
    above = sorted((r for r in regions if r.centroid.y >= yc), key=lambda r: -r.centroid.x)
    return below + above


def _merge_smallest(regions: list[Polygon]) -> list[Polygon] | None:
    """Join the smallest region to a neighbour, preferring a union that stays convex."""
    i = int(np.argmin([r.area for r in regions]))
    best, best_score = -1, -1.0
    for j, r in enumerate(regions):
        if j == i:
            continue
        length = shared_length(regions[i], r)
        if length <= 0.3:
            continue
        union = shapely.union(regions[i], r)
        convex = union.area >= 0.98 * union.convex_hull.area
        score = length + (100.0 if convex else 0.0)
        if score > best_score:
            best, best_score = j, score
    if best < 0:
        return None
    j = best
    merged = largest_polygon(shapely.set_precision(shapely.union(regions[i], regions[j]), 1e-6))
    out = [r for k, r in enumerate(regions) if k not in (i, j)]
    out.insert(min(i, j), merged)
    return out


def _allocate(counts_total: int, areas: list[float], region_areas: list[float]) -> list[int]:
    """Rooms per region (contiguous in program order, each >= 1), matching areas."""
    r = len(region_areas)
    cum_rooms = np.cumsum(areas) / sum(areas)
    cum_regions = np.cumsum(region_areas) / sum(region_areas)
    counts, start = [], 0
    for k in range(r):
        left = r - k - 1
        if k == r - 1:
            n = counts_total - start
        else:
            n = int(np.searchsorted(cum_rooms, cum_regions[k] - 1e-9, side="left")) + 1 - start
            n = int(np.clip(n, 1, counts_total - start - left))
        counts.append(n)
        start += n
    return counts


_LARGE_TYPES = {"bedroom": 0.5, "family room": 0.15, "office": 0.15, "game room": 0.05,
                "library": 0.05, "television room": 0.1}


def _relabel_by_size(cells: list[Cell], fixed: int, rng: np.random.Generator) -> list[Cell]:
    """Swap labels where that clearly fits room sizes better (a closet in a 20 m^2 room); a small
    room type left in a room over 3x its typical size becomes a large type instead."""
    typical = {t.name: t.typical_area_m2 for t in room_types()}
    labels = [c.label for c in cells]

    def cost(label: str, area: float) -> float:
        return abs(np.log(area / typical[label]))

    for _ in range(2):
        for i in range(fixed, len(cells)):
            for j in range(i + 1, len(cells)):
                a, b = cells[i].polygon.area, cells[j].polygon.area
                before = cost(labels[i], a) + cost(labels[j], b)
                after = cost(labels[j], a) + cost(labels[i], b)
                if after < before - 0.7:
                    labels[i], labels[j] = labels[j], labels[i]
    names, p = list(_LARGE_TYPES), np.array(list(_LARGE_TYPES.values()))
    for i in range(fixed, len(cells)):
        if labels[i] in _SMALL_TYPES and cells[i].polygon.area > 3.0 * typical[labels[i]]:
            labels[i] = names[int(rng.choice(len(names), p=p / p.sum()))]
    return [Cell(lab, c.polygon) for lab, c in zip(labels, cells)]


def plan_storey(*, skeleton: Skeleton, program: list[ProgramRoom], rng: np.random.Generator,
                angled: float, arcs: float) -> list[Cell] | None:
    """Cells of one storey: hallways first, then the staircase, then the program rooms.

    angled / arcs: probability of each partition wall being tilted / circular. None if the program
    does not fit the regions.
    """
    halls = list(skeleton.hallways)
    regions = _order_regions(list(skeleton.regions), skeleton.hallways)
    if not program:
        return None
    while len(regions) > len(program):
        merged = _merge_smallest(regions)
        if merged is None:
            # No neighbour to join: the leftover becomes part of the hallway (an entrance hall).
            i = int(np.argmin([r.area for r in regions]))
            near = [(k, shared_length(regions[i], h)) for k, h in enumerate(halls)]
            k, length = max(near, key=lambda o: o[1], default=(-1, 0.0))
            if length <= 0.3:
                return None
            union = largest_polygon(shapely.set_precision(shapely.union(halls[k], regions[i]), 1e-6))
            if union is None or union.area < halls[k].area + regions[i].area - 1e-3:
                return None
            halls[k] = union
            merged = [r for j, r in enumerate(regions) if j != i]
        regions = merged
    cells = [Cell("hallway", clean(h)) for h in halls]
    if skeleton.stair is not None:
        cells.append(Cell("staircase", skeleton.stair.polygon))
    fixed = len(cells)
    areas = [p.area for p in program]
    counts = _allocate(len(program), areas, [r.area for r in regions])
    start = 0
    for region, n in zip(regions, counts):
        part = treemap(region, areas[start : start + n], rng=rng, angled=angled, arcs=arcs)
        if part is None:
            return None
        for p, poly in zip(program[start : start + n], part):
            poly = clean(poly)
            if poly is None:
                return None
            cells.append(Cell(p.label, poly))
        start += n
    return _relabel_by_size(cells, fixed, rng)
