"""``build_house``: one procedurally generated, furnished building with its mesh and ground truth.

Steps (all drawn from ``np.random.default_rng(seed)``, so a seed always gives the same house):
style (``questmaps.synth.style``: footprint, rotation, wall style, storeys, open plan, ...) ->
dimensions (walls 0.08-0.3 m, exterior thicker; storey height 2.3-3.5 m; lintels 2.0-2.2 m) ->
footprint and shared skeleton (hallway spine, staircase) -> a room program and plan per storey ->
interiors, doorways, windows -> furniture -> scanner stations -> mesh -> world frame (rotated by
``rotation_deg`` about +z and shifted). Plans that do not work out (a room that cannot be reached,
a program that does not fit) are redrawn with the same generator.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import shapely
from shapely import affinity
from shapely.geometry import Polygon

from questmaps.scene import Level, ObjectGT, RoomGT, TransitionGT
from questmaps.synth.footprint import make_footprint
from questmaps.synth.geom import rectangle
from questmaps.synth.house import House
from questmaps.synth.layout import make_skeleton, plan_storey
from questmaps.synth.mesh import MeshBuilder
from questmaps.synth.program import draw_program
from questmaps.synth.stairs import build_stairs, stair_size
from questmaps.synth.storey import Dims, Storey, add_to_mesh, furnish, place_scanners, realise
from questmaps.synth.style import draw_style

GENERATOR_VERSION = "1.1"

# A ground-truth transition is the doorway's footprint through the wall extended this far into
# each of the two rooms: the threshold zone a robot crosses. A bare wall-thickness strip is 2-6
# cells wide at 0.05 m, too thin for mask IoU to say anything stable about a detector.
TRANSITION_MARGIN_M = 0.15
_ATTEMPTS = 40
_STREAM_OFFICE = 5  # the office-floor style keys' own random stream of a seed


def _dims(rng: np.random.Generator) -> Dims:
    height = rng.uniform(2.3, 3.5)
    wall_t = rng.uniform(0.08, 0.2)
    ext_t = rng.uniform(max(wall_t, 0.15), 0.3)
    door_top = min(rng.uniform(2.0, 2.2), height - 0.1)
    window_top = min(rng.uniform(2.0, 2.2), height - 0.15)
    return Dims(wall_t=wall_t, ext_t=ext_t, height=height, slab=rng.uniform(0.2, 0.35),
                door_top=door_top, sill=rng.uniform(0.6, 1.0), window_top=window_top,
                stair_kind="straight" if rng.random() < 0.4 else "U", riser=rng.uniform(0.165, 0.19),
                tread=rng.uniform(0.25, 0.3), stair_width=rng.uniform(0.95, 1.25))


def _plan(style: dict, dims: Dims, n_rooms: list[int], rng: np.random.Generator):
    """Skeleton and cells per storey, or None when this draw does not work out."""
    two = len(n_rooms) == 2
    n0 = n_rooms[0]
    office = style["building"] == "office"
    corridor = two or n0 >= 8 or (n0 >= 5 and rng.random() < 0.85) or (office and n0 >= 4)
    stair = None
    if two:
        stair = stair_size(kind=dims.stair_kind, rise_total=dims.height + dims.slab,
                           tread=dims.tread, width=dims.stair_width, wall_t=dims.wall_t,
                           riser=dims.riser)
    guess = draw_program(building=style["building"],
                         n_rooms=max(max(n_rooms) - int(corridor) - int(two), 1), ground=True, rng=rng)
    area = sum(p.area for p in guess) * rng.uniform(1.15, 1.3) + (stair[0] * stair[1] if stair else 0)
    curved = style["wall_style"] == "curved"
    chamfer = style["wall_style"] == "angled" and (rng.random() < 0.5 or n0 <= 5)
    fp = make_footprint(shape=style["footprint"], area=area, bay=curved and rng.random() < 0.6,
                        chamfer=chamfer, rng=rng, min_length=(stair[0] + 3.0) if stair else 0.0)
    cw = rng.uniform(1.6, 2.4) if office else rng.uniform(1.0, 1.5)
    sk = make_skeleton(footprint=fp, corridor=corridor, corridor_width=cw, stair_size=stair,
                       split_hallways=n0 >= 9, rng=rng)
    if sk is None:
        return None
    angled = rng.uniform(0.15, 0.35) if style["wall_style"] == "angled" else 0.0
    arcs = rng.uniform(0.25, 0.5) if curved else 0.0
    plans = []
    for level, n in enumerate(n_rooms):
        m = n - len(sk.hallways) - int(sk.stair is not None)
        if m < 1:
            return None
        for _ in range(4):
            program = draw_program(building=style["building"], n_rooms=m, ground=level == 0, rng=rng)
            cells = plan_storey(skeleton=sk, program=program, rng=rng, angled=angled, arcs=arcs)
            if cells is None:
                continue
            # A curved / angled house must show such a wall (on its ground floor at least).
            curve_ok = not curved or fp.bay is not None or _has_curve([cells])
            angle_ok = style["wall_style"] != "angled" or chamfer or _has_angle([cells])
            if level > 0 or (curve_ok and angle_ok):
                break
        else:
            return None
        plans.append(cells)
    return sk, plans


def _has_curve(plans) -> bool:
    return any(len(c.polygon.exterior.coords) > 12 for cells in plans for c in cells)


def _has_angle(plans) -> bool:
    for cells in plans:
        for c in cells:
            ring = np.asarray(c.polygon.exterior.coords)
            d = np.diff(ring, axis=0)
            ang = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 90.0
            long = np.hypot(d[:, 0], d[:, 1]) > 0.5
            if np.any(long & (np.minimum(ang, 90.0 - ang) > 5.0)):
                return True
    return False


def _world(rotation_deg: float, offset: np.ndarray):
    c, s = np.cos(np.radians(rotation_deg)), np.sin(np.radians(rotation_deg))
    rot3 = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def poly(p: Polygon) -> Polygon:
        return affinity.affine_transform(p, [c, -s, s, c, offset[0], offset[1]])

    def points(x: np.ndarray) -> np.ndarray:
        return x @ rot3.T + np.array([offset[0], offset[1], 0.0])

    return rot3, poly, points


def build_house(
    *,
    seed: int,
    min_rooms: int = 3,
    max_rooms: int = 15,
    two_storey_share: float = 0.15,
    style: dict | None = None,
    heldout_styles: tuple[str, ...] = (),
    office_floor_share: float = 0.0,
) -> House:
    """A furnished house with mesh and ground truth, the same for the same arguments.

    min_rooms / max_rooms: rooms per storey (hallways and staircases included).
    style: overrides of the drawn style (keys and values: ``questmaps.synth.style``); raises
        InputError on unknown keys or values. heldout_styles: style tokens never drawn.
    office_floor_share: share of buildings drawn as office floors (``questmaps.synth.office``;
        0 keeps every other house as it was).
    Returns a ``House`` in world metres (z up): mesh, rooms (interiors), transitions (doorway
    strips through the wall; stairs between storeys), objects, levels, scanner stations, and
    ``meta`` with the seed, the full style and the dimensions drawn.
    """
    rng = np.random.default_rng(seed)
    st = draw_style(rng=rng, min_rooms=min_rooms, max_rooms=max_rooms,
                    two_storey_share=two_storey_share, style=style, heldout_styles=heldout_styles,
                    office_floor_share=office_floor_share,
                    office_rng=np.random.default_rng([seed, _STREAM_OFFICE]))
    if st["building"] == "office_floor":
        return _build_office_floor(st, seed, rng)
    n0 = max(st["n_rooms"], 3) if st["two_storey"] else st["n_rooms"]
    n_rooms = [n0]
    if st["two_storey"]:
        # Upper storeys hold about as many rooms as the ground floor.
        n1 = int(np.clip(n0 + rng.integers(-2, 3), max(min_rooms, 3), max(max_rooms, 3)))
        n_rooms.append(n0 if style and "n_rooms" in style else n1)
    base_z = float(rng.uniform(-0.5, 0.5))
    offset = rng.uniform(-20.0, 20.0, size=2)
    for _ in range(_ATTEMPTS):
        dims = _dims(rng)
        planned = _plan(st, dims, n_rooms, rng)
        if planned is None:
            continue
        house = _realise_house(planned, dims, st, base_z, rng)
        if house is not None:
            break
    else:  # pragma: no cover - the generator is built so that this does not happen
        raise RuntimeError(f"seed {seed}: no valid house after {_ATTEMPTS} attempts")
    storeys, stairs = house
    rot3, to_world, to_world_pts = _world(st["rotation_deg"], offset)
    return _assemble(storeys, stairs, dims, st, seed, rot3, to_world, to_world_pts, offset, base_z,
                     planned[0].footprint.polygon)


def _build_office_floor(st: dict, seed: int, rng: np.random.Generator) -> House:
    """One office floor (``questmaps.synth.office``): corridor plan, passages without a lintel,
    glass partitions, desks in open-plan rooms."""
    from questmaps.synth.office import plan_office

    base_z = float(rng.uniform(-0.5, 0.5))
    offset = rng.uniform(-20.0, 20.0, size=2)
    extra = {"passage_share": float(rng.uniform(0.1, 0.4)), "glass_share": float(rng.uniform(0.1, 0.5))}
    for _ in range(_ATTEMPTS):
        dims = dataclasses.replace(_dims(rng), height=float(rng.uniform(2.7, 3.6)))
        planned = plan_office(plan=st["office_plan"], size_m=st["floor_m"], ground=True, rng=rng)
        if planned is None:
            continue
        sk, cells = planned
        house = _realise_house((sk, [cells]), dims, st, base_z, rng, office=extra)
        if house is not None:
            break
    else:  # pragma: no cover - the generator is built so that this does not happen
        raise RuntimeError(f"seed {seed}: no valid office floor after {_ATTEMPTS} attempts")
    storeys, stairs = house
    rot3, to_world, to_world_pts = _world(st["rotation_deg"], offset)
    built = _assemble(storeys, stairs, dims, st, seed, rot3, to_world, to_world_pts, offset, base_z,
                      sk.footprint.polygon)
    built.meta["office"] = extra
    return built


def _realise_house(planned, dims: Dims, st: dict, base_z: float, rng: np.random.Generator,
                   office: dict | None = None):
    sk, plans = planned
    storeys: list[Storey] = []
    first = 0
    for level, cells in enumerate(plans):
        floor_z = base_z + level * (dims.height + dims.slab)
        s = realise(skeleton=sk, cells=cells, level=level, floor_z=floor_z, first_id=first,
                    dims=dims, open_plan=st["open_plan"], closed_doors=st["closed_doors"],
                    upper=level > 0, rng=rng, **(office or {}))
        if s is None:
            return None
        storeys.append(s)
        first += len(cells)
    stairs = None
    if len(storeys) == 2:
        low = storeys[0]
        stairs = build_stairs(cell=sk.stair, interior=low.interiors[low.stair_index],
                              kind=dims.stair_kind, z0=low.floor_z, z1=storeys[1].floor_z,
                              riser=dims.riser, width=dims.stair_width)
        if stairs is None:
            return None
    n_obj = 0
    for s in storeys:
        area = stairs.footprint if stairs is not None else None
        furnish(s, dims=dims, stair_area=area, first_object_id=n_obj, rng=rng, dense=office is not None)
        n_obj += len(s.objects)
        place_scanners(s, stair_area=area, rng=rng)
    return storeys, stairs


def _assemble(storeys, stairs, dims, st, seed, rot3, to_world, to_world_pts, offset, base_z,
              footprint: Polygon) -> House:
    mesh = MeshBuilder()
    for k, s in enumerate(storeys):
        upper = storeys[1] if (stairs is not None and k == 0) else None
        add_to_mesh(mesh, s, dims=dims,
                    floor_hole=stairs.shaft if (stairs is not None and k == 1) else None,
                    ceiling_hole=stairs.shaft if upper is not None else None,
                    stairs=stairs if upper is not None else None,
                    upper_floor_z=upper.floor_z if upper is not None else None,
                    stair_room_upper=(upper.first_id + upper.stair_index) if upper else -1)
    v, t, cls, room = mesh.arrays()
    v = to_world_pts(v.astype(np.float64)).astype(np.float32)
    rooms, transitions, objects, levels, scanners, scanner_rooms = [], [], [], [], [], []
    for s in storeys:
        levels.append(Level(index=s.level, floor_z=float(s.floor_z), ceiling_z=float(s.ceiling_z)))
        for k, (cell, interior) in enumerate(zip(s.cells, s.interiors)):
            rooms.append(RoomGT(room_id=s.first_id + k, level=s.level, label=cell.label,
                                polygon=to_world(interior)))
        for op in s.doors:
            transitions.append(TransitionGT(
                transition_id=len(transitions), level=s.level, polygon=to_world(transition_region(op)),
                room_a=s.first_id + op.rooms[0], room_b=s.first_id + op.rooms[1],
                kind=op.kind, has_lintel=op.has_lintel))
        for o in s.objects:
            objects.append(dataclasses.replace(o, center=to_world_pts(o.center[None])[0],
                                               rotation=rot3 @ o.rotation))
        for p, rid in s.scanners:
            scanners.append(to_world_pts(p[None])[0])
            scanner_rooms.append(rid)
    if stairs is not None:
        low, up = storeys
        a, b = low.first_id + low.stair_index, up.first_id + up.stair_index
        transitions.append(TransitionGT(transition_id=len(transitions), level=0,
                                        polygon=to_world(stairs.footprint), room_a=a, room_b=b,
                                        kind="stairs", has_lintel=False))
        foot = stairs.footprint
        mrr = np.asarray(shapely.minimum_rotated_rectangle(foot).exterior.coords)[:4]
        e0, e1 = mrr[1] - mrr[0], mrr[2] - mrr[1]
        yaw = float(np.arctan2(e0[1], e0[0]))
        c3 = np.array([*foot.centroid.coords[0], (low.floor_z + up.floor_z) / 2])
        cz, sz = np.cos(yaw), np.sin(yaw)
        r = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
        half = np.array([np.linalg.norm(e0) / 2, np.linalg.norm(e1) / 2, (up.floor_z - low.floor_z) / 2])
        objects.append(ObjectGT(object_id=len(objects), room_id=a, level=0, category="stairs",
                                center=to_world_pts(c3[None])[0], rotation=rot3 @ r, half_extents=half))
    meta = {
        "generator": "questmaps.synth.build", "generator_version": GENERATOR_VERSION,
        "seed": int(seed), "style": dict(st),
        "dims": {k: (float(v) if isinstance(v, (float, np.floating)) else v)
                 for k, v in dataclasses.asdict(dims).items()},
        "offset_xy": [float(offset[0]), float(offset[1])], "base_z": float(base_z),
        "footprint_wkt": to_world(footprint).wkt,
        "rooms_per_level": [len(s.cells) for s in storeys],
    }
    return House(
        vertices=v, triangles=t, triangle_class=cls, triangle_room=room,
        scanner_positions=np.asarray(scanners, np.float32).reshape(-1, 3),
        scanner_rooms=np.asarray(scanner_rooms, np.int32), levels=levels, rooms=rooms,
        transitions=transitions, objects=objects, meta=meta,
    )


def transition_region(op) -> Polygon:
    """The GT polygon of a doorway ``op`` (a ``doors.Opening``): its width along the wall by the
    wall thickness plus ``TRANSITION_MARGIN_M`` on both sides (local house frame)."""
    depth = op.strip.area / max(op.width, 1e-6)
    return rectangle(op.center, op.along, op.width / 2, depth / 2 + TRANSITION_MARGIN_M)
