"""A plausible hand-held walk through every room of a generated house, for rendering RGB-D frames.

The walker visits the rooms depth-first over the doorway graph (open doorways before closed doors,
stairs last), walking between rooms through the doorways' centres. Inside a room it walks from the
doorway it came in by to one to three stations spread over the room's free floor (the interior
shrunk away from the walls, minus the furniture footprints), looking around once (a full turn of
yaw over the room's frames) with the camera tilted down, so every wall and every object of the
room is seen. Then it films each object of the room from a few sides, at camera heights between
knee-high and eye level, tilted toward it (``questmaps.synth.views``), walking from one viewpoint
to the nearest next. Frames are taken only inside rooms; the distance walked in between still
counts for the pose drift of the renderer.
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import numpy as np
import shapely
import shapely.ops
from shapely.geometry import Point

from questmaps.errors import InputError
from questmaps.scene import Level, ObjectGT, RoomGT, TransitionGT
from questmaps.synth.views import footprint, object_views, tour

_WALL_CLEARANCE = 0.45  # m, how far from walls the walker's stations stay
_OBJECT_CLEARANCE = 0.25  # m, around furniture footprints
_GRID = 0.2  # m, candidate station spacing
_M2_PER_STATION = 10.0  # one more standing point per this much floor (up to max_stations)
_PITCH_SWING_DEG = 12.0  # the walker looks up and down this much around the mean tilt
_TURNS = 1.5  # full turns of yaw the walker makes in each room
_EDGE_WEIGHT = {"door_open": 1.0, "opening": 1.0, "door_closed": 3.0, "stairs": 10.0}


@dataclass(frozen=True)
class CameraPose:
    """One planned frame: camera centre (3,) world m, yaw/pitch/roll rad, the room it is in, and
    the distance (m) walked since the previous frame (0 for the first).

    yaw: heading of the optical axis about +z from +x; pitch: up (+) / down (-) tilt of the axis.
    """

    position: np.ndarray
    yaw: float
    pitch: float
    roll: float
    room_id: int
    walked_m: float


def camera_to_world(position: np.ndarray, yaw: float, pitch: float, roll: float = 0.0) -> np.ndarray:
    """float64 (4, 4) camera-to-world pose in the OpenCV camera convention (x right, y down,
    z forward) for a camera at ``position`` looking along (yaw, pitch) with ``roll`` about z."""
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    forward = np.array([cp * cy, cp * sy, sp])
    right = np.array([sy, -cy, 0.0])
    down = np.cross(forward, right)
    cr, sr = np.cos(roll), np.sin(roll)
    right, down = cr * right + sr * down, -sr * right + cr * down
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, down, forward, position
    return pose


def free_floor(room: RoomGT, objects: list[ObjectGT],
               obstacles: shapely.Geometry | None = None) -> shapely.Geometry:
    """Where the walker may stand in ``room``: away from walls, furniture and ``obstacles``
    (other footprints in world XY, e.g. open door leaves); may be empty."""
    free = room.polygon.buffer(-_WALL_CLEARANCE)
    feet = [footprint(o).buffer(_OBJECT_CLEARANCE) for o in objects if o.room_id == room.room_id]
    if obstacles is not None and not obstacles.is_empty:
        feet.append(obstacles.buffer(_OBJECT_CLEARANCE))
    if feet:
        free = free.difference(shapely.union_all(feet))
    return free


def room_stations(room: RoomGT, objects: list[ObjectGT], *, max_stations: int = 3,
                  obstacles: shapely.Geometry | None = None) -> np.ndarray:
    """float64 (S, 2) standing points spread over the room's free floor (farthest-point order)."""
    free = free_floor(room, objects, obstacles)
    if free.is_empty or free.area < 1e-3:  # a cramped room: the spot farthest from everything
        return _clearest_spot(room, objects, obstacles)[None]
    x0, y0, x1, y1 = free.bounds
    gx, gy = np.meshgrid(np.arange(x0, x1 + 1e-9, _GRID), np.arange(y0, y1 + 1e-9, _GRID))
    cand = np.c_[gx.ravel(), gy.ravel()]
    cand = cand[shapely.contains_xy(free, cand[:, 0], cand[:, 1])]
    largest = max(shapely.get_parts(free), key=lambda g: g.area)
    start = np.asarray(shapely.ops.polylabel(largest, tolerance=0.05).coords[0], float)
    if len(cand) == 0:
        return start[None]
    n = int(np.clip(room.polygon.area // _M2_PER_STATION + 1, 1, max_stations))
    chosen = [start]
    dist = np.linalg.norm(cand - start, axis=1)
    for _ in range(n - 1):
        k = int(np.argmax(dist))
        if dist[k] < 1.0:
            break
        chosen.append(cand[k])
        dist = np.minimum(dist, np.linalg.norm(cand - cand[k], axis=1))
    return np.asarray(chosen)


def _clearest_spot(room: RoomGT, objects: list[ObjectGT],
                   obstacles: shapely.Geometry | None) -> np.ndarray:
    """float64 (2,) the point of the room farthest from its walls and furniture footprints."""
    inner = room.polygon.buffer(-0.1)
    inner = room.polygon if inner.is_empty else inner
    x0, y0, x1, y1 = inner.bounds
    step = _GRID / 2
    gx, gy = np.meshgrid(np.arange(x0, x1 + 1e-9, step), np.arange(y0, y1 + 1e-9, step))
    cand = np.c_[gx.ravel(), gy.ravel()]
    cand = cand[shapely.contains_xy(inner, cand[:, 0], cand[:, 1])]
    if len(cand) == 0:
        return np.asarray(room.polygon.representative_point().coords[0], float)
    pts = shapely.points(cand)
    clear = shapely.distance(room.polygon.boundary, pts)  # the walls round a hole too (a ring corridor)
    for o in objects:
        if o.room_id == room.room_id:
            clear = np.minimum(clear, shapely.distance(footprint(o), pts))
    if obstacles is not None and not obstacles.is_empty:
        clear = np.minimum(clear, shapely.distance(obstacles, pts))
    return cand[int(np.argmax(clear))]


def _door_graph(rooms: list[RoomGT], transitions: list[TransitionGT]) -> nx.Graph:
    g = nx.Graph()
    g.add_nodes_from(r.room_id for r in rooms)
    for t in transitions:
        if t.room_a in g and t.room_b in g and t.room_a != t.room_b:
            w = _EDGE_WEIGHT.get(t.kind, 1.0)
            if not g.has_edge(t.room_a, t.room_b) or g[t.room_a][t.room_b]["weight"] > w:
                c = t.polygon.centroid
                g.add_edge(t.room_a, t.room_b, weight=w, door=np.array([c.x, c.y]), level=t.level,
                           kind=t.kind)
    return g


def visit_order(rooms: list[RoomGT], transitions: list[TransitionGT]) -> list[int]:
    """Room ids in walking order: depth first over doorways, cheapest doorway first; rooms no
    doorway reaches are appended (the walker is carried there)."""
    g = _door_graph(rooms, transitions)
    order: list[int] = []
    for start in sorted(g.nodes, key=lambda r: (next(x.level for x in rooms if x.room_id == r), r)):
        if start in order:
            continue
        tree = nx.minimum_spanning_tree(g.subgraph(nx.node_connected_component(g, start)))
        order.extend(nx.dfs_preorder_nodes(tree, start, sort_neighbors=sorted))
    return order


def plan_walk(
    rooms: list[RoomGT],
    transitions: list[TransitionGT],
    objects: list[ObjectGT],
    levels: list[Level],
    *,
    frames_per_room: int,
    camera_height_m: float,
    pitch_deg: float,
    rng: np.random.Generator,
    obstacles: shapely.Geometry | None = None,
    views_per_object: int = 0,
    height_range_m: tuple[float, float] = (1.0, 1.7),
) -> list[CameraPose]:
    """The frames of a walk through every room, in walking order: ``frames_per_room`` looking
    round each room, then up to ``views_per_object`` of each of its objects (camera heights in
    ``height_range_m`` above the floor; 0: no object views).

    obstacles: footprints (world XY) the walker keeps clear of besides the objects' boxes.
    """
    if frames_per_room < 1:
        raise InputError(f"frames_per_room must be >= 1, got {frames_per_room}")
    if not rooms:
        raise InputError("the house has no rooms to walk through")
    floor = {lv.index: lv.floor_z for lv in levels}
    by_id = {r.room_id: r for r in rooms}
    g = _door_graph(rooms, transitions)
    poses: list[CameraPose] = []
    here: np.ndarray | None = None
    prev_room: int | None = None
    since_last = 0.0
    for rid in visit_order(rooms, transitions):
        room = by_id[rid]
        z = floor.get(room.level, 0.0) + camera_height_m
        stations = room_stations(room, objects, obstacles=obstacles)
        entry = None
        if here is not None and prev_room is not None:
            try:
                path = nx.shortest_path(g, prev_room, rid, weight="weight")
            except nx.NetworkXNoPath:
                path = [rid]
            for a, b in zip(path[:-1], path[1:]):
                door = np.r_[g[a][b]["door"], floor.get(by_id[b].level, 0.0) + camera_height_m]
                since_last += float(np.linalg.norm(door - here))
                here = door
            if len(path) > 1:  # step in from the doorway, clear of the jambs
                inner = room.polygon.buffer(-0.3)
                inner = room.polygon if inner.is_empty else inner
                near = shapely.ops.nearest_points(inner, Point(*here[:2]))[0]
                entry = np.array([near.x, near.y, z])
                since_last += float(np.linalg.norm(entry - here))
                here = entry
        stations3 = np.c_[stations, np.full(len(stations), z)]
        route = stations3 if entry is None else np.vstack([entry[None], stations3])
        if here is not None and entry is None:  # carried to a room no doorway reaches
            since_last += float(np.linalg.norm(route[0] - here))
        seg = np.linalg.norm(np.diff(route, axis=0), axis=1)
        arc = np.r_[0.0, np.cumsum(seg)]
        total = arc[-1]
        s = (np.arange(frames_per_room) + 0.5) / frames_per_room * total
        pts = np.stack([np.interp(s, arc, route[:, k]) for k in range(3)], axis=1)
        if total == 0.0:
            pts = np.repeat(route[:1], frames_per_room, axis=0)
        if len(route) > 1 and total > 0:
            d = route[1] - route[0]
            heading = float(np.arctan2(d[1], d[0]))
        else:
            heading = float(rng.uniform(0.0, 2.0 * np.pi))
        turn = _TURNS * 2.0 * np.pi * np.arange(frames_per_room) / frames_per_room
        yaw = heading + rng.choice([-1.0, 1.0]) * turn + rng.normal(0.0, 0.05, frames_per_room)
        phase = rng.uniform(0.0, 2.0 * np.pi)
        pitch = np.deg2rad(pitch_deg + _PITCH_SWING_DEG * np.sin(2.0 * turn + phase))
        bob = rng.normal(0.0, 0.02, frames_per_room)
        roll = np.deg2rad(rng.normal(0.0, 1.0, frames_per_room))
        step = np.r_[0.0, np.linalg.norm(np.diff(pts, axis=0), axis=1)]
        step[0] = since_last + (float(np.linalg.norm(pts[0] - route[0])) if here is not None else 0)
        for k in range(frames_per_room):
            p = pts[k] + [0.0, 0.0, bob[k]]
            poses.append(CameraPose(position=p, yaw=float(yaw[k]), pitch=float(pitch[k]),
                                    roll=float(roll[k]), room_id=rid, walked_m=float(step[k])))
        here, prev_room, since_last = pts[-1], rid, 0.0
        views = object_views(room, objects, views=views_per_object, floor_z=floor.get(room.level, 0.0),
                             height_range_m=height_range_m, rng=rng, obstacles=obstacles)
        for v in tour(views, here):
            roll_v = float(np.deg2rad(rng.normal(0.0, 1.0)))
            poses.append(CameraPose(position=v.position, yaw=v.yaw, pitch=v.pitch, roll=roll_v,
                                    room_id=rid, walked_m=float(np.linalg.norm(v.position - here))))
            here = v.position
    return poses


def inside_room(pose: CameraPose, room: RoomGT) -> bool:
    """Whether the planned camera stands inside its room's floor outline."""
    return bool(room.polygon.buffer(1e-6).contains(Point(*pose.position[:2])))
