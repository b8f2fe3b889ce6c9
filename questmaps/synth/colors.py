"""Surface colours of a simulated scan: per surface class, per room and per object.

Real scans carry colour cues a map builder may use (tiled bathrooms, white ceilings, a room's
wall paint, a dark television), so colours are drawn per house from the material table
``questmaps/data/scan_colors.json`` with per-room and per-object variation. Shading and sensor
noise are added per point by ``shade_points``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import cv2
import numpy as np
import shapely

from questmaps.synth.house import SURFACE_CLASSES, House

_LOOKUP_CELL = 0.05  # m, room-lookup raster resolution
_N_CLASSES = max(SURFACE_CLASSES.values()) + 1


@lru_cache(maxsize=1)
def material_table() -> dict:
    """The colour table (``questmaps/data/scan_colors.json``) as a dict."""
    return json.loads(resources.files("questmaps.data").joinpath("scan_colors.json").read_text())


class RoomLookup:
    """Which room (dense index into ``house.rooms``) a world point lies in, by a 5 cm raster.

    One raster per level; a point's level is the highest level whose floor is below it.
    """

    def __init__(self, house: House) -> None:
        self.n_rooms = len(house.rooms)
        floors = sorted({lv.index: lv.floor_z for lv in house.levels}.items())
        self.level_ids = np.array([i for i, _ in floors], np.int64)
        self.floor_z = np.array([z for _, z in floors], np.float64)
        if not house.rooms:
            self.origin = np.zeros(2)
            self.rasters = np.zeros((1, 1, 1), np.int16)
            return
        polys = [r.polygon for r in house.rooms]
        lo = np.min([p.bounds[:2] for p in polys], axis=0) - 1.0
        hi = np.max([p.bounds[2:] for p in polys], axis=0) + 1.0
        self.origin = lo
        w, h = np.ceil((hi - lo) / _LOOKUP_CELL).astype(int) + 1
        n_levels = max(len(self.level_ids), 1)
        self.rasters = np.zeros((n_levels, h, w), np.int16)  # dense room index + 1, 0 = none
        level_slot = {int(lv): k for k, lv in enumerate(self.level_ids)}
        for k, room in enumerate(house.rooms):
            slot = level_slot.get(int(room.level), 0)
            for part in shapely.get_parts(room.polygon):
                ext = (np.asarray(part.exterior.coords)[:, :2] - lo) / _LOOKUP_CELL
                cv2.fillPoly(self.rasters[slot], [np.round(ext).astype(np.int32)], int(k + 1))
                for ring in part.interiors:
                    hole = (np.asarray(ring.coords)[:, :2] - lo) / _LOOKUP_CELL
                    cv2.fillPoly(self.rasters[slot], [np.round(hole).astype(np.int32)], 0)

    def room_index(self, points: np.ndarray) -> np.ndarray:
        """int64 (N,) position in ``house.rooms`` of each float (N, 3) point's room, -1 if none."""
        h, w = self.rasters.shape[1:]
        # The rasters have an empty 1 m border, so clipping sends outside points to "no room".
        col = np.clip((points[:, 0] - self.origin[0]) * (1.0 / _LOOKUP_CELL), 0, w - 1).astype(
            np.intp
        )
        row = np.clip((points[:, 1] - self.origin[1]) * (1.0 / _LOOKUP_CELL), 0, h - 1).astype(
            np.intp
        )
        if self.rasters.shape[0] == 1:
            found = self.rasters[0, row, col]
        else:
            slot = np.searchsorted(self.floor_z, points[:, 2] + 0.05, side="right") - 1
            found = self.rasters[np.clip(slot, 0, self.rasters.shape[0] - 1), row, col]
        return found.astype(np.int64) - 1


@dataclass(frozen=True)
class SurfacePalette:
    """Colours of one house's surfaces (RGB floats in [0, 1]).

    triangle_rgb: float32 (T, 3) colour of each triangle that has a fixed colour.
    needs_room: bool (T,) triangles whose colour depends on the room they face (walls, and floors
        or ceilings that belong to no room): coloured by ``class_room_rgb`` at the hit.
    class_room_rgb: float32 (n_classes, n_rooms + 1, 3); the last room row is "no room".
    """

    triangle_rgb: np.ndarray
    needs_room: np.ndarray
    class_room_rgb: np.ndarray


def dense_room_index(house: House, room_ids: np.ndarray) -> np.ndarray:
    """int64 position in ``house.rooms`` of each ``room_id`` in ``room_ids`` (-1 where unknown)."""
    room_ids = np.asarray(room_ids, np.int64)
    ids = np.array([r.room_id for r in house.rooms], np.int64)
    if len(ids) == 0:
        return np.full(room_ids.shape, -1, np.int64)
    order = np.argsort(ids, kind="stable")
    pos = np.clip(np.searchsorted(ids[order], room_ids), 0, len(ids) - 1)
    return np.where(ids[order][pos] == room_ids, order[pos], -1)


def _pick(rng: np.random.Generator, choices: list, spread: float) -> np.ndarray:
    base = np.asarray(choices[int(rng.integers(len(choices)))], np.float64)
    return np.clip(base * rng.normal(1.0, spread, 3), 0.0, 1.0)


def _object_of_triangles(house: House, tri_ids: np.ndarray) -> np.ndarray:
    """int64 (len(tri_ids),) index of the ``house.objects`` box holding each triangle centroid."""
    out = np.full(len(tri_ids), -1, np.int64)
    if len(tri_ids) == 0 or not house.objects:
        return out
    cent = house.vertices[house.triangles[tri_ids]].mean(axis=1).astype(np.float64)
    best = np.full(len(tri_ids), np.inf)
    for k, ob in enumerate(house.objects):
        local = (cent - np.asarray(ob.center, np.float64)) @ np.asarray(ob.rotation, np.float64)
        excess = np.max(np.abs(local) - np.asarray(ob.half_extents, np.float64), axis=1)
        hit = (excess <= 0.02) & (excess < best)  # smallest overshoot wins where boxes nest
        out[hit], best[hit] = k, excess[hit]
    return out


def surface_palette(house: House, *, rng: np.random.Generator) -> SurfacePalette:
    """Draw the colours of every surface of ``house`` (deterministic for a given ``rng`` state)."""
    table = material_table()
    n_rooms = len(house.rooms)
    cls = np.asarray(house.triangle_class)
    room_of_tri = np.asarray(house.triangle_room)

    # Per-room colours of walls, floors and ceilings; the last row is "outside any room".
    crr = np.zeros((_N_CLASSES, n_rooms + 1, 3), np.float64)
    house_ceiling = _pick(rng, table["ceiling"], 0.01)
    for k, room in enumerate(house.rooms):
        crr[SURFACE_CLASSES["wall"], k] = _pick(rng, table["wall_paint"], 0.03)
        crr[SURFACE_CLASSES["ceiling"], k] = np.clip(house_ceiling * rng.normal(1, 0.01, 3), 0, 1)
        kinds = table["floor_by_label"].get(room.label, table["floor_by_label"]["default"])
        names = sorted(kinds)
        p = np.array([kinds[n] for n in names], np.float64)
        kind = names[int(rng.choice(len(names), p=p / p.sum()))]
        crr[SURFACE_CLASSES["floor"], k] = _pick(rng, table["floor"][kind], 0.04)
    crr[:, n_rooms] = 0.8
    crr[SURFACE_CLASSES["floor"], n_rooms] = _pick(rng, table["floor"]["wood"], 0.04)
    crr[SURFACE_CLASSES["wall"], n_rooms] = _pick(rng, table["wall_paint"], 0.03)

    per_class = {
        SURFACE_CLASSES["door_leaf"]: _pick(rng, table["door_leaf"], 0.02),
        SURFACE_CLASSES["window"]: _pick(rng, table["window"], 0.02),
        SURFACE_CLASSES["stairs"]: _pick(rng, table["stairs"], 0.03),
    }
    tri_rgb = np.full((len(cls), 3), 0.8, np.float64)
    for c, rgb in per_class.items():
        tri_rgb[cls == c] = rgb
    tri_room_dense = dense_room_index(house, room_of_tri)
    tri_room_dense[tri_room_dense < 0] = n_rooms
    for c in ("floor", "ceiling", "wall"):
        sel = cls == SURFACE_CLASSES[c]
        tri_rgb[sel] = crr[SURFACE_CLASSES[c], tri_room_dense[sel]]

    # Furniture: one colour per object (by category where the table knows it).
    furn = np.flatnonzero(cls == SURFACE_CLASSES["furniture"])
    obj_colors = np.array(
        [
            _pick(rng, table["object_by_category"].get(ob.category, table["furniture"]), 0.05)
            for ob in house.objects
        ]
        + [_pick(rng, table["furniture"], 0.05)],
        np.float64,
    )
    owner = _object_of_triangles(house, furn)
    tri_rgb[furn] = obj_colors[np.where(owner >= 0, owner, len(house.objects))]

    needs_room = (room_of_tri < 0) & np.isin(
        cls, [SURFACE_CLASSES["floor"], SURFACE_CLASSES["ceiling"], SURFACE_CLASSES["wall"]]
    )
    return SurfacePalette(
        triangle_rgb=tri_rgb.astype(np.float32),
        needs_room=needs_room,
        class_room_rgb=crr.astype(np.float32),
    )


def shade_points(
    base_rgb: np.ndarray,
    cos_incidence: np.ndarray,
    exposure: np.ndarray,
    *,
    rng: np.random.Generator,
    noise: float = 0.025,
) -> np.ndarray:
    """Per-point colours as the scanner's camera would record them.

    base_rgb: float32 (N, 3) surface colour in [0, 1] (overwritten); cos_incidence: float32 (N,)
    |cos| of the angle between the ray and the surface normal; exposure: float32 (3,) gain of
    the station (exposure times white balance). noise: std of the per-point brightness noise.
    Returns uint8 (N, 3).
    """
    light = rng.standard_normal(len(base_rgb), dtype=np.float32)
    light *= noise
    light += 0.62 + 0.38 * cos_incidence  # ambient + Lambertian term of the scanner's own view
    rgb = base_rgb
    rgb *= light[:, None]
    rgb *= 255.0 * np.asarray(exposure, np.float32)
    np.clip(rgb, 0.0, 255.0, out=rgb)
    return rgb.astype(np.uint8)
