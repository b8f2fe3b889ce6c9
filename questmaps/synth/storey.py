"""One storey of a generated house, realised in the local plan frame (XY metres, world z):
room interiors, wall solid, doorways, windows, furniture, scanner stations and its mesh parts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Polygon

from questmaps.scene import ObjectGT
from questmaps.synth.doors import (
    Opening,
    connect_rooms,
    exterior_openings,
    glass_partitions,
    keepout,
)
from questmaps.synth.furnish import furnish_room
from questmaps.synth.geom import polygons_of
from questmaps.synth.layout import Cell, Skeleton
from questmaps.synth.mesh import MeshBuilder
from questmaps.synth.stairs import StairGeometry, door_zone

_LEAF_T = 0.04  # m, door leaf thickness
_GLASS_T = 0.02  # m


@dataclass
class Dims:
    """House-wide dimensions (m): wall thicknesses, storey height, slab, door and window heights."""

    wall_t: float
    ext_t: float
    height: float
    slab: float
    door_top: float
    sill: float
    window_top: float
    stair_kind: str
    riser: float
    tread: float
    stair_width: float


@dataclass
class Storey:
    """A realised storey (local frame). Room ``k`` of the storey has global id ``first_id + k``."""

    level: int
    floor_z: float
    ceiling_z: float
    first_id: int
    cells: list[Cell]
    interiors: list[Polygon]
    walls: Polygon
    doors: list[Opening]
    exterior: list[Opening]
    stair_index: int
    objects: list[ObjectGT] = field(default_factory=list)
    scanners: list[tuple[np.ndarray, int]] = field(default_factory=list)


def realise(*, skeleton: Skeleton, cells: list[Cell], level: int, floor_z: float, first_id: int,
            dims: Dims, open_plan: float, closed_doors: float, upper: bool,
            rng: np.random.Generator, passage_share: float = 0.0,
            glass_share: float = 0.0) -> Storey | None:
    """Interiors, walls and openings of a planned storey; None if the plan does not work out.

    passage_share: share of the links into a hallway that are passages without a lintel;
    glass_share: share of the rooms off a hallway whose corridor wall is partly glass (office
    floors; 0 draws nothing, so houses keep their random stream).
    """
    inner = skeleton.footprint.polygon.buffer(-dims.ext_t, join_style="mitre")
    interiors = []
    for c in cells:
        parts = polygons_of(c.polygon.buffer(-dims.wall_t / 2, join_style="mitre").intersection(inner))
        if len(parts) != 1:  # a room whose interior falls apart (a thin neck) is redrawn
            return None
        poly = parts[0]
        if poly.area < 1.0 or poly.buffer(-0.3).is_empty:
            return None
        interiors.append(shapely.set_precision(poly, 1e-6))
    walls = skeleton.footprint.polygon.difference(shapely.union_all(interiors))
    stair_index = next((k for k, c in enumerate(cells) if c.label == "staircase"), -1)
    zones = {}
    if stair_index >= 0 and skeleton.stair is not None:
        zones[stair_index] = door_zone(skeleton.stair, kind=dims.stair_kind, upper=upper)
    # Door lines end just inside the neighbouring walls (see doors._door_line): keep 0.1 m jambs.
    margin = dims.wall_t / 2 + 0.13
    doors = connect_rooms(cells=[c.polygon for c in cells], interiors=interiors,
                          labels=[c.label for c in cells], walls=walls, wall_t=dims.wall_t,
                          margin=margin, door_top=dims.door_top, open_plan=open_plan,
                          closed_doors=closed_doors, zones=zones, rng=rng, passage_share=passage_share)
    if doors is None:
        return None
    glass = glass_partitions(cells=[c.polygon for c in cells], interiors=interiors,
                             labels=[c.label for c in cells], doors=doors, wall_t=dims.wall_t,
                             margin=margin, height=dims.height, share=glass_share,
                             rng=rng) if glass_share > 0 else []
    exterior = exterior_openings(cells=[c.polygon for c in cells], labels=[c.label for c in cells],
                                 outline=skeleton.footprint.polygon, ext_t=dims.ext_t,
                                 sill=dims.sill, window_top=dims.window_top,
                                 door_top=dims.door_top, front_door=level == 0,
                                 taken=[d.cutter for d in doors + glass], rng=rng) + glass
    return Storey(level=level, floor_z=floor_z, ceiling_z=floor_z + dims.height, first_id=first_id,
                  cells=cells, interiors=interiors, walls=walls, doors=doors, exterior=exterior,
                  stair_index=stair_index)


def _desk_areas(interior: Polygon, size: float = 4.5) -> list[Polygon]:
    """A large room cut into about ``size`` m squares along its longest side (open-plan desks)."""
    ring = np.asarray(shapely.minimum_rotated_rectangle(interior).exterior.coords)[:4]
    e0, e1 = ring[1] - ring[0], ring[3] - ring[0]
    n0, n1 = max(1, round(np.linalg.norm(e0) / size)), max(1, round(np.linalg.norm(e1) / size))
    out = []
    for a in range(n0):
        for b in range(n1):
            p = ring[0] + e0 * a / n0 + e1 * b / n1
            q = Polygon([p, p + e0 / n0, p + e0 / n0 + e1 / n1, p + e1 / n1])
            out.extend(polygons_of(interior.intersection(q), min_area=4.0))
    return out


def furnish(storey: Storey, *, dims: Dims, stair_area: Polygon | None, first_object_id: int,
            rng: np.random.Generator, dense: bool = False) -> None:
    """Fill ``storey.objects`` (furniture per room, clear of door swings and the stair).

    dense: large offices and labs (over 30 m^2) are furnished per ~4.5 m square (desk clusters
    of an open-plan office) rather than as one room.
    """
    next_id = first_object_id
    for k, (cell, interior) in enumerate(zip(storey.cells, storey.interiors)):
        ko = [keepout(op, room=k, interiors=storey.interiors, wall_t=dims.wall_t)
              for op in storey.doors if k in op.rooms]
        ko += [keepout(op, room=k, interiors=storey.interiors, wall_t=dims.ext_t)
               for op in storey.exterior if op.kind == "front_door" and op.rooms[0] == k]
        if k == storey.stair_index and stair_area is not None:
            ko.append(stair_area.buffer(0.05))
        areas = [interior]
        if dense and cell.label in ("office", "classroom") and interior.area > 30.0:
            areas = _desk_areas(interior) or [interior]
        for area in areas:
            objs = furnish_room(label=cell.label, polygon=area, room_id=storey.first_id + k,
                                level=storey.level, floor_z=storey.floor_z, rng=rng,
                                first_object_id=next_id, keepout=ko, ceiling_z=storey.ceiling_z)
            storey.objects.extend(objs)
            next_id += len(objs)


def _footprint(o: ObjectGT) -> Polygon:
    axes = o.rotation[:2, :2] * o.half_extents[:2]
    signs = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], float)
    return Polygon(o.center[:2] + signs @ axes.T)


def place_scanners(storey: Storey, *, stair_area: Polygon | None, rng: np.random.Generator) -> None:
    """1-3 tripod stations per room (by area) in free floor space, 1.2-1.7 m above the floor."""
    by_room: dict[int, list[Polygon]] = {}
    for o in storey.objects:
        if o.center[2] - o.half_extents[2] < storey.floor_z + 1.8:
            by_room.setdefault(o.room_id, []).append(_footprint(o).buffer(0.25))
    for k, interior in enumerate(storey.interiors):
        rid = storey.first_id + k
        count = 1 if interior.area < 15 else (2 if interior.area < 40 else 3)
        blocked = list(by_room.get(rid, []))
        if k == storey.stair_index and stair_area is not None:
            blocked.append(stair_area.buffer(0.1))
        free = interior.buffer(-0.35)
        if blocked and not free.is_empty:
            free = free.difference(shapely.union_all(blocked))
        if free.is_empty:
            continue
        x0, y0, x1, y1 = free.bounds
        pts = np.c_[rng.uniform(x0, x1, 256), rng.uniform(y0, y1, 256)]
        pts = pts[shapely.contains_xy(free, pts[:, 0], pts[:, 1])]
        chosen: list[np.ndarray] = []
        for _ in range(min(count, len(pts))):
            if chosen:
                d = np.min(np.linalg.norm(pts[:, None] - np.array(chosen)[None], axis=2), axis=1)
                chosen.append(pts[int(np.argmax(d))])
            else:
                chosen.append(pts[int(rng.integers(len(pts)))])
        for p in chosen:
            z = storey.floor_z + rng.uniform(1.2, 1.7)
            storey.scanners.append((np.array([p[0], p[1], z]), rid))


def _leaf(mesh: MeshBuilder, op: Opening, storey: Storey, dims: Dims, wall_t: float) -> None:
    h = (min(op.z1, dims.height) - 0.01) / 2
    z = storey.floor_z + h
    yaw = float(np.arctan2(op.along[1], op.along[0]))
    if op.kind in ("door_closed", "front_door"):
        mesh.add_box(np.array([*op.center, z]), yaw,
                     np.array([op.width / 2 - 0.005, _LEAF_T / 2, h]), "door_leaf", -1)
        return
    n = np.array([-op.along[1], op.along[0]])
    probe = op.center + n * (wall_t / 2 + 0.15)
    side = 1.0 if storey.interiors[op.swing].distance(shapely.Point(*probe)) < 0.1 else -1.0
    hinge = op.center + op.hinge * op.along * op.width / 2 + side * n * (wall_t / 2 + _LEAF_T / 2)
    closed_dir = -op.hinge * op.along
    d = np.cos(op.leaf_angle) * closed_dir + np.sin(op.leaf_angle) * side * n
    c = hinge + d * (op.width / 2 - 0.005)
    mesh.add_box(np.array([c[0], c[1], z]), float(np.arctan2(d[1], d[0])),
                 np.array([op.width / 2 - 0.01, _LEAF_T / 2, h]), "door_leaf", storey.first_id + op.swing)


def add_to_mesh(mesh: MeshBuilder, storey: Storey, *, dims: Dims, floor_hole: Polygon | None,
                ceiling_hole: Polygon | None, stairs: StairGeometry | None,
                upper_floor_z: float | None, stair_room_upper: int) -> None:
    """Floors, ceilings, walls, door leaves, windows, furniture (and stairs) of a storey."""
    f, c = storey.floor_z, storey.ceiling_z
    for k, interior in enumerate(storey.interiors):
        rid = storey.first_id + k
        floor = interior if (k != storey.stair_index or floor_hole is None) else interior.difference(floor_hole)
        ceil = interior if (k != storey.stair_index or ceiling_hole is None) else interior.difference(ceiling_hole)
        mesh.add_horizontal(floor, f, "floor", rid, up=True)
        mesh.add_horizontal(ceil, c, "ceiling", rid, up=False)
    for op in storey.doors + [e for e in storey.exterior if e.kind == "front_door"]:
        mesh.add_horizontal(op.strip, f, "floor", -1, up=True)
        if not op.has_lintel:
            mesh.add_horizontal(op.strip, c, "ceiling", -1, up=False)
    holes = [(op.cutter, f + op.z0, f + op.z1) for op in storey.doors + storey.exterior]
    mesh.add_walls(storey.walls, floor_z=f, ceiling_z=c, holes=holes)
    for op in storey.doors:
        if op.kind in ("door_open", "door_closed"):
            _leaf(mesh, op, storey, dims, dims.wall_t)
    for op in storey.exterior:
        yaw = float(np.arctan2(op.along[1], op.along[0]))
        if op.kind == "front_door":
            _leaf(mesh, op, storey, dims, dims.ext_t)
        else:
            zc = f + (op.z0 + op.z1) / 2
            mesh.add_box(np.array([*op.center, zc]), yaw,
                         np.array([op.width / 2, _GLASS_T / 2, (op.z1 - op.z0) / 2]), "window", -1)
    for o in storey.objects:
        mesh.add_box_rot(o.center, o.rotation, o.half_extents, "furniture", o.room_id)
    if stairs is not None and upper_floor_z is not None:
        rid = storey.first_id + storey.stair_index
        for b in stairs.steps:
            mesh.add_box(b.center, b.yaw, b.half, "stairs", rid)
        for b in stairs.railings:
            mesh.add_box(b.center, b.yaw, b.half, "stairs", stair_room_upper)
        mesh.add_vertical_rings(stairs.shaft, c, upper_floor_z, "wall", -1)
