"""Small bundles for the viewer's tests: a demo-like house, and a grid of many rooms."""

from __future__ import annotations

import numpy as np
from map_fakes import objects_table
from shapely.geometry import box

from questmaps.raster.grid import rasterize
from questmaps.scene import Level
from questmaps.topomap import MapBundle, MapRoom, MapTransition, write_bundle

# (label, x0, y0, x1, y1, object captions): a hallway along y = 4..5.5 with rooms on both sides
HOUSE = [
    ("hallway", 0.0, 4.0, 12.0, 5.5, ["coat rack", "lamp"]),
    ("kitchen", 0.0, 0.0, 4.0, 4.0, ["stove", "oven", "fridge", "sink", "cabinet"]),
    ("living room", 4.0, 0.0, 9.0, 4.0, ["sofa", "television", "coffee table", "armchair"]),
    ("bathroom", 9.0, 0.0, 12.0, 4.0, ["toilet", "shower", "bathroom sink", "towel"]),
    ("bedroom", 0.0, 5.5, 5.0, 9.5, ["bed", "pillow", "wardrobe", "nightstand"]),
    ("office", 5.0, 5.5, 9.0, 9.5, ["desk", "office chair", "computer monitor", "bookshelf"]),
    ("closet", 9.0, 5.5, 12.0, 9.5, ["clothes", "shelf"]),
]


def house_bundle(embedder, *, points: bool = True, seed: int = 0) -> MapBundle:
    """Seven rooms on one level around a hallway, each joined to the hallway by a doorway; room
    embeddings are the normalised mean of their objects' caption embeddings (as the averaged
    labeler makes them); a cloud of floor and wall points labelled by room when ``points``."""
    rng = np.random.default_rng(seed)
    rooms, doors, cents, caps, owner = [], [], [], [], []
    for i, (label, x0, y0, x1, y1, objs) in enumerate(HOUSE):
        e = embedder.encode(objs)
        m = e.mean(0)
        rooms.append(MapRoom(i, 0, box(x0 + 0.05, y0 + 0.05, x1 - 0.05, y1 - 0.05), label, 0.8,
                             (m / np.linalg.norm(m)).astype(np.float32), 0.9, len(objs)))
        for j, c in enumerate(objs):
            t = (j + 1) / (len(objs) + 1)
            cents.append((x0 + t * (x1 - x0), y0 + (0.3 + 0.4 * t) * (y1 - y0), 0.5))
            caps.append(c)
            owner.append(i)
        if i:
            y = 4.0 if y1 <= 4.0 else 5.5
            xm = 0.5 * (x0 + x1)
            doors.append(MapTransition(i, 0, box(xm - 0.45, y - 0.1, xm + 0.45, y + 0.1), 0, i, 0.9))
    objs = objects_table(cents, caps, embedder)
    objs.frame["room_id"] = np.array(owner, np.int32)
    b = MapBundle(
        scene_id="house_demo",
        levels=[Level(0, 0.0, 2.6)],
        rooms=rooms,
        transitions=doors,
        objects=objs,
        embedder=embedder.name,
        embedding_dim=embedder.dim,
        meta={"segmenter": "test", "labeler": "test", "notes": []},
    )
    if points:
        xy = rng.uniform([0, 0], [12, 9.5], (6000, 2))
        z = np.where(rng.random(6000) < 0.7, 0.0, rng.uniform(0, 2.6, 6000))
        b.points = np.column_stack([xy, z]).astype(np.float32)
        rid = np.full(6000, -1, np.int32)
        for r in rooms:
            x0, y0, x1, y1 = r.polygon.bounds
            rid[(xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)] = r.room_id
        b.point_rooms = rid
        b.rasters = [rasterize(b.points, floor_z=0.0, ceiling_z=2.6)]
    return b


def grid_bundle(n_rooms: int, embedder, *, levels: int = 1) -> MapBundle:
    """``n_rooms`` 3x3 m rooms on a square grid per level, doorways to the right and upper
    neighbour; labels and objects cycle through kitchen, bedroom, bathroom."""
    from map_fakes import ROOM_WORDS

    names = list(ROOM_WORDS)
    side = int(np.ceil(np.sqrt(n_rooms / levels)))
    per_level = side * side
    rooms, doors, cents, caps, owner = [], [], [], [], []
    for i in range(n_rooms):
        lv, k = divmod(i, per_level)
        gx, gy = k % side, k // side
        label = names[i % 3]
        cap = ROOM_WORDS[label].split()[1:3]
        e = embedder.encode([" ".join(cap)])[0]
        rooms.append(MapRoom(i, lv, box(3.2 * gx, 3.2 * gy, 3.2 * gx + 3, 3.2 * gy + 3), label,
                             0.9, e, 0.9, 2))
        cents += [(3.2 * gx + 1, 3.2 * gy + 1, 0.5 + 3 * lv), (3.2 * gx + 2, 3.2 * gy + 2, 0.5 + 3 * lv)]
        caps += cap
        owner += [i, i]
        if gx and i - 1 >= lv * per_level:
            doors.append(MapTransition(len(doors), lv, box(3.2 * gx - 0.2, 3.2 * gy + 1.1,
                                                           3.2 * gx, 3.2 * gy + 1.9), i - 1, i))
        if gy:
            doors.append(MapTransition(len(doors), lv, box(3.2 * gx + 1.1, 3.2 * gy - 0.2,
                                                           3.2 * gx + 1.9, 3.2 * gy), i - side, i))
    objs = objects_table(cents, caps, embedder)
    objs.frame["room_id"] = np.array(owner, np.int32)
    objs.frame["level"] = (np.array(owner) // per_level).astype(np.int16)
    level_ids = sorted({r.level for r in rooms})
    return MapBundle(
        scene_id=f"grid_{n_rooms}",
        levels=[Level(k, 3.0 * k, 3.0 * k + 2.6) for k in level_ids],
        rooms=rooms,
        transitions=doors,
        objects=objs,
        embedder=embedder.name,
        embedding_dim=embedder.dim,
        meta={"segmenter": "test", "notes": []},
    )


def write(bundle: MapBundle, path):
    return write_bundle(bundle, path)
