"""The labeler's data: rooms with the objects inside them (ground-truth object-to-room association).

A ``RoomObjects`` holds, for one room, the captions a tagger gave its objects, their embeddings
and centroids. Sources:

* scene folders (``rooms_from_scene_folders``): the generated benchmark's scenes, split by the
  ``split`` column of ``scenes.parquet`` (or each scene.json's ``meta.split``); each GT object is
  captioned by the synthetic tagger (``questmaps.label.tagger``), seeded per scene and room;
* furnished rooms (``furnished_rooms``): a fast generator of extra *training* rooms, random room
  polygons furnished by ``questmaps.synth.furnish.furnish_room`` and tagged the same way, with no
  walls, doors or scans (so it costs ~10 ms a room instead of a whole house);
* fused 3D object maps (``rooms_from_object_maps``): the objects the object_map stage found in
  a scene's posed RGB-D frames, put into the GT rooms (the labeler trained on what a real scan gives);
* Matterport3D ``.house`` files (``questmaps.datasets.matterport3d.rooms_from_house``).
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from rich.progress import track
from shapely.geometry import Point, Polygon, box

from questmaps.embed.text import TextEmbedder
from questmaps.errors import InputError
from questmaps.io.scene_folder import is_scene_folder, read_scene
from questmaps.label.room_types import LABEL_INDEX, ROOM_LABELS, room_types
from questmaps.label.tagger import tag_objects
from questmaps.scene import Scene

SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class RoomObjects:
    """One room and its detected objects.

    key: ``"<scene_id>/<room_id>"`` (unique within a dataset).
    label: the true room type (``ROOM_LABELS``) or ``"unlabeled"`` when unknown.
    captions: k caption strings; embeddings: float32 (k, D) unit rows (captions embedded);
    centroids: float32 (k, 3) world metres; area_m2: floor area of the room polygon (m^2).
    """

    key: str
    label: str
    captions: tuple[str, ...]
    embeddings: np.ndarray
    centroids: np.ndarray
    area_m2: float

    def __len__(self) -> int:
        return len(self.captions)


def _random_point_in(polygon: Polygon, rng: np.random.Generator) -> np.ndarray:
    x0, y0, x1, y1 = polygon.bounds
    for _ in range(50):
        p = rng.uniform((x0, y0), (x1, y1))
        if polygon.contains(Point(p)):
            return p
    return np.array(polygon.representative_point().coords[0])


def tag_room(
    *, key: str, label: str, categories: list[str], centers: np.ndarray, polygon: Polygon,
    floor_z: float, rng: np.random.Generator, embedder: TextEmbedder, tagger: dict | None = None,
) -> RoomObjects:
    """Caption one room's GT objects with the synthetic tagger and embed the captions.

    centers: float (n, 3) world metres of the GT objects. A duplicate detection sits at its
    source's centre + N(0, 0.1 m); a spurious one at a random point of ``polygon``, 0-2 m up.
    """
    tags = tag_objects(categories, rng=rng, **(tagger or {}))
    cents = np.zeros((len(tags), 3), np.float32)
    seen: set[int] = set()
    for i, t in enumerate(tags):
        if t.source >= 0:
            jitter = rng.normal(0, 0.1, 3) if t.source in seen else 0.0
            cents[i] = np.asarray(centers[t.source]) + jitter
            seen.add(t.source)
        else:
            xy = _random_point_in(polygon, rng)
            cents[i] = (xy[0], xy[1], floor_z + rng.uniform(0, 2))
    captions = tuple(t.caption for t in tags)
    emb = embedder.encode(list(captions)) if captions else np.zeros((0, embedder.dim), np.float32)
    return RoomObjects(key, label, captions, emb, cents, float(polygon.area))


def _scene_seed(scene_id: str, seed: int) -> int:
    # a stable per-scene seed (Python's hash() is salted per process)
    return (seed * 1_000_003 + sum((i + 1) * ord(c) for i, c in enumerate(scene_id))) % (2**32)


def rooms_from_scene(
    scene: Scene, *, embedder: TextEmbedder, seed: int = 0, tagger: dict | None = None
) -> list[RoomObjects]:
    """Every GT room of ``scene`` with its GT objects captioned by the tagger (rooms without
    objects included, with k = 0). Objects with room_id -1 or an unknown room are ignored."""
    by_room: dict[int, list] = defaultdict(list)
    for o in scene.objects:
        by_room[o.room_id].append(o)
    floors = {lv.index: lv.floor_z for lv in scene.levels}
    out = []
    for room in sorted(scene.rooms, key=lambda r: r.room_id):
        objs = by_room.get(room.room_id, [])
        rng = np.random.default_rng([_scene_seed(scene.scene_id, seed), room.room_id])
        centers = np.array([o.center for o in objs], np.float32).reshape(-1, 3)
        out.append(tag_room(
            key=f"{scene.scene_id}/{room.room_id}", label=room.label, categories=[o.category for o in objs],
            centers=centers, polygon=room.polygon, floor_z=floors.get(room.level, 0.0), rng=rng,
            embedder=embedder, tagger=tagger,
        ))
    return out


def scene_splits(scenes_dir: str | Path) -> dict[str, str]:
    """scene folder name -> split, from ``scenes.parquet`` (columns scene_id, split) or, without
    it, from each scene.json's ``meta.split``. Raises ``InputError`` when neither is there."""
    scenes_dir = Path(scenes_dir)
    table_path = scenes_dir / "scenes.parquet"
    if table_path.is_file():
        table = pq.read_table(table_path)
        if not {"scene_id", "split"} <= set(table.column_names):
            raise InputError("scenes table needs columns scene_id and split", table_path)
        rows = table.select(["scene_id", "split"]).to_pylist()
        return {str(r["scene_id"]): str(r["split"]) for r in rows}
    if not scenes_dir.is_dir():
        raise InputError("scenes folder not found", scenes_dir)
    out = {}
    for d in sorted(p for p in scenes_dir.iterdir() if is_scene_folder(p)):
        try:
            meta = json.loads((d / "scene.json").read_text()).get("meta", {})
        except json.JSONDecodeError:
            raise InputError("invalid JSON", d / "scene.json") from None
        if "split" in meta:
            out[d.name] = str(meta["split"])
    if not out:
        raise InputError("no scenes.parquet and no scene folders with meta.split", scenes_dir)
    return out


def rooms_from_scene_folders(
    scenes_dir: str | Path, *, split: str, embedder: TextEmbedder, seed: int = 0,
    tagger: dict | None = None,
) -> list[RoomObjects]:
    """Rooms of the scenes of one split (``train`` | ``val`` | ``test``), tagged and embedded."""
    if split not in SPLITS:
        raise InputError(f"unknown split {split!r} (choose from {', '.join(SPLITS)})")
    scenes_dir = Path(scenes_dir)
    names = sorted(n for n, s in scene_splits(scenes_dir).items() if s == split)
    out: list[RoomObjects] = []
    for name in track(names, description=f"tagging {split} scenes", transient=True):
        folder = scenes_dir / name
        if not is_scene_folder(folder):
            raise InputError(f"scene {name!r} of the scenes table has no scene folder", folder)
        out.extend(rooms_from_scene(read_scene(folder, load_points=False), embedder=embedder,
                                    seed=seed, tagger=tagger))
    return out


def rooms_from_object_map(scene: Scene, objects_path: str | Path, *, embedder: TextEmbedder) -> list[RoomObjects]:
    """Every GT room of ``scene`` with the objects of a fused 3D object map (an objects table,
    ``questmaps objects`` / the object_map stage) in it: an object goes to the GT room of its level
    whose polygon holds its centroid, else to the nearest one (ground-truth association, as
    ``rooms_from_scene``, but with the objects and captions the map found, not the GT ones)."""
    from shapely import STRtree

    from questmaps.objects.table import read_objects_table

    table = read_objects_table(objects_path, expected_dim=embedder.dim, expected_embedder=embedder.name)
    rooms = sorted(scene.rooms, key=lambda r: r.room_id)
    captions = table.frame["caption"].astype(str).to_numpy()
    obj_level = table.frame["level"].to_numpy() if "level" in table.frame else np.zeros(len(table), int)
    owner = np.full(len(table), -1)
    for lv in sorted({r.level for r in rooms}):
        idx = [i for i, r in enumerate(rooms) if r.level == lv]
        on = np.flatnonzero(obj_level == lv) if len({r.level for r in rooms}) > 1 else np.arange(len(table))
        if not len(on) or not idx:
            continue
        tree = STRtree([rooms[i].polygon for i in idx])
        pts = [Point(*table.centroids[j, :2]) for j in on]
        nearest = tree.nearest(pts)
        inside = tree.query(pts, predicate="within")  # (2, m): point index, polygon index
        best = np.asarray(nearest)
        best[inside[0]] = inside[1]
        owner[on] = np.asarray(idx)[best]
    out = []
    for k, room in enumerate(rooms):
        sel = owner == k
        out.append(RoomObjects(key=f"{scene.scene_id}/{room.room_id}", label=room.label,
                               captions=tuple(captions[sel]), embeddings=table.embeddings[sel],
                               centroids=table.centroids[sel].astype(np.float32), area_m2=float(room.polygon.area)))
    return out


def rooms_from_object_maps(
    scenes_dir: str | Path, objects_dir: str | Path, *, split: str, embedder: TextEmbedder,
) -> list[RoomObjects]:
    """``rooms_from_object_map`` for the scenes of one split whose object map is in
    ``objects_dir/<scene_id>/objects.parquet``; a scene of the split without one is an error."""
    if split not in SPLITS:
        raise InputError(f"unknown split {split!r} (choose from {', '.join(SPLITS)})")
    scenes_dir, objects_dir = Path(scenes_dir), Path(objects_dir)
    names = sorted(n for n, s in scene_splits(scenes_dir).items() if s == split)
    out: list[RoomObjects] = []
    for name in track(names, description=f"object maps of {split} scenes", transient=True):
        path = objects_dir / name / "objects.parquet"
        if not path.is_file():
            raise InputError(f"no object map for {split} scene {name} (run the object_map stage on the "
                             f"{split} split)", path)
        out.extend(rooms_from_object_map(read_scene(scenes_dir / name, load_points=False), path, embedder=embedder))
    return out


def _random_room_polygon(label: str, rng: np.random.Generator) -> Polygon:
    """A rectangle (sometimes L-shaped) with an area drawn around the type's typical area."""
    typical = {t.name: t.typical_area_m2 for t in room_types()}[label]
    area = float(np.clip(typical * rng.lognormal(0.0, 0.35), 1.5, 120.0))
    long_thin = label in ("hallway", "staircase")
    aspect = rng.uniform(2.5, 6.0) if long_thin else rng.uniform(1.0, 2.2)
    w = np.sqrt(area * aspect)
    d = area / w
    poly = box(0, 0, w, d)
    if not long_thin and area > 8 and rng.random() < 0.3:  # L-shape: cut one corner
        poly = poly.difference(box(w * rng.uniform(0.5, 0.75), d * rng.uniform(0.5, 0.75), w, d))
    return poly


def furnished_rooms(
    n: int, *, embedder: TextEmbedder, seed: int, label_power: float = 0.5, tagger: dict | None = None,
) -> list[RoomObjects]:
    """``n`` extra training rooms: random polygons furnished by ``furnish_room`` and tagged.

    Labels are drawn with probability proportional to (Matterport3D frequency) ** ``label_power``:
    0.5 flattens the long tail so rare types get examples, 1 keeps the natural frequencies,
    0 is uniform.
    """
    from questmaps.synth.furnish import furnish_room

    if n < 0:
        raise InputError(f"number of furnished rooms must be >= 0, got {n}")
    freq = np.array([t.frequency for t in room_types()]) ** label_power
    p = freq / freq.sum()
    out = []
    for i in track(range(n), description="furnishing rooms", transient=True):
        rng = np.random.default_rng([seed, i])  # room i is the same whatever n is
        label = ROOM_LABELS[int(rng.choice(len(ROOM_LABELS), p=p))]
        poly = _random_room_polygon(label, rng)
        objs = furnish_room(label=label, polygon=poly, room_id=i, level=0, floor_z=0.0, rng=rng, ceiling_z=2.6)
        centers = np.array([o.center for o in objs], np.float32).reshape(-1, 3)
        out.append(tag_room(key=f"furnished-{seed}/{i}", label=label, categories=[o.category for o in objs],
                            centers=centers, polygon=poly, floor_z=0.0, rng=rng, embedder=embedder,
                            tagger=tagger))
    return out


def labeled(rooms: list[RoomObjects]) -> list[RoomObjects]:
    """The rooms whose label is one of the 23 room types (what training and metrics use)."""
    return [r for r in rooms if r.label in LABEL_INDEX]


def check_training_labels(rooms: list[RoomObjects], *, where: str = "training data") -> None:
    """Refuse labels outside the 23 room types (+ ``unlabeled``) instead of dropping them silently."""
    bad = sorted({r.label for r in rooms if r.label not in LABEL_INDEX and r.label != "unlabeled"})
    if bad:
        raise InputError(f"{where} has room labels outside the 23 room types: {bad[:5]}")
