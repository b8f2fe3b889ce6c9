"""Furnishing priors read from the package data tables (all sizes in metres).

* ``questmaps/data/object_sizes.csv``: one row per fine-grained object category:
  ``category, mpcat40, w_min, w_max, d_min, d_max, h_min, h_max, against_wall, on_floor``.
  ``w`` runs along the wall the object stands against, ``d`` away from it, ``h`` up. ``mpcat40`` is
  one of the 34 object classes of Chen et al. (``questmaps/data/object_classes.csv``), so every
  category maps onto the Matterport3D (mpcat40-derived) vocabulary. ``on_floor = 0``: the object
  rests on another one or hangs on a wall (see the relations table).
* ``questmaps/data/furniture.csv``: the room-type x category co-occurrence table
  ``room_type, category, p_present, mean_count``: the probability that a room of that type holds
  the category at all, and the mean number of instances when it does (>= 1).
* ``questmaps/data/object_relations.csv``: where an object goes
  ``category, relation, target, weight, side, gap_min, gap_max, z_min, z_max`` with relation one of
  ``cover`` (flat floor cover, furniture may stand on it), ``floor`` (the default: against a wall
  if ``against_wall``, else free-standing), ``near`` (next to an instance of ``target`` on its
  ``side``: front | sides | any, ``gap`` m away), ``on`` (on top of an instance of ``target``),
  ``wall`` (hung on a wall, bottom ``z_min..z_max`` m above the floor). Several rows per category
  are alternatives drawn by ``weight`` among those whose target is present. A category without
  rows is placed by ``floor``.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Literal

from questmaps.label.room_types import ROOM_LABELS

RelationKind = Literal["cover", "floor", "near", "on", "wall"]
SideKind = Literal["front", "sides", "any"]


@dataclass(frozen=True)
class ObjectSize:
    """Size ranges (m) of one category; ``w`` along the wall, ``d`` away from it, ``h`` up."""

    category: str
    mpcat40: str
    w: tuple[float, float]
    d: tuple[float, float]
    h: tuple[float, float]
    against_wall: bool
    on_floor: bool


@dataclass(frozen=True)
class Relation:
    """One placement alternative of a category (see the module docstring)."""

    category: str
    relation: RelationKind
    target: str | None
    weight: float
    side: SideKind
    gap: tuple[float, float]
    z: tuple[float, float]


@dataclass(frozen=True)
class RoomFurniture:
    """One row of the co-occurrence table: P(category in room) and mean count when present."""

    category: str
    p_present: float
    mean_count: float


def _rows(name: str) -> list[dict[str, str]]:
    text = resources.files("questmaps.data").joinpath(name).read_text()
    return list(csv.DictReader(text.splitlines()))


def _pair(row: dict[str, str], lo: str, hi: str, default: float = 0.0) -> tuple[float, float]:
    a = float(row[lo]) if row.get(lo) else default
    b = float(row[hi]) if row.get(hi) else a
    if b < a:
        raise ValueError(f"{row['category']}: {lo} > {hi}")
    return a, b


@lru_cache(maxsize=1)
def object_classes() -> tuple[str, ...]:
    """The 34 mpcat40-derived object classes of Chen et al. (in table order)."""
    return tuple(r["name"] for r in _rows("object_classes.csv"))


@lru_cache(maxsize=1)
def object_sizes() -> dict[str, ObjectSize]:
    """Category -> size ranges, from ``object_sizes.csv`` (validated against the 34 classes)."""
    classes = set(object_classes())
    out: dict[str, ObjectSize] = {}
    for r in _rows("object_sizes.csv"):
        if r["mpcat40"] not in classes:
            raise ValueError(f"object_sizes.csv: {r['category']}: unknown class {r['mpcat40']!r}")
        out[r["category"]] = ObjectSize(
            category=r["category"],
            mpcat40=r["mpcat40"],
            w=_pair(r, "w_min", "w_max"),
            d=_pair(r, "d_min", "d_max"),
            h=_pair(r, "h_min", "h_max"),
            against_wall=r["against_wall"] == "1",
            on_floor=r["on_floor"] == "1",
        )
    return out


@lru_cache(maxsize=1)
def object_relations() -> dict[str, tuple[Relation, ...]]:
    """Category -> its placement alternatives, from ``object_relations.csv``."""
    sizes = object_sizes()
    out: dict[str, list[Relation]] = {}
    for r in _rows("object_relations.csv"):
        cat, target = r["category"], (r["target"] or None)
        if cat not in sizes or (target is not None and target not in sizes):
            raise ValueError(f"object_relations.csv: unknown category in {cat!r} -> {target!r}")
        if r["relation"] not in ("cover", "floor", "near", "on", "wall"):
            raise ValueError(f"object_relations.csv: {cat}: unknown relation {r['relation']!r}")
        out.setdefault(cat, []).append(
            Relation(
                category=cat,
                relation=r["relation"],  # type: ignore[arg-type]
                target=target,
                weight=float(r["weight"]),
                side=(r["side"] or "any"),  # type: ignore[arg-type]
                gap=_pair(r, "gap_min", "gap_max"),
                z=_pair(r, "z_min", "z_max"),
            )
        )
    return {k: tuple(v) for k, v in out.items()}


@lru_cache(maxsize=1)
def room_furniture() -> dict[str, tuple[RoomFurniture, ...]]:
    """Room type -> its co-occurrence rows, from ``furniture.csv`` (every one of the 23 types)."""
    sizes = object_sizes()
    out: dict[str, list[RoomFurniture]] = {name: [] for name in ROOM_LABELS}
    for r in _rows("furniture.csv"):
        if r["room_type"] not in out or r["category"] not in sizes:
            raise ValueError(f"furniture.csv: unknown row {r['room_type']!r}, {r['category']!r}")
        row = RoomFurniture(r["category"], float(r["p_present"]), float(r["mean_count"]))
        if not (0.0 <= row.p_present <= 1.0 and row.mean_count >= 1.0):
            raise ValueError(f"furniture.csv: bad numbers in {r}")
        out[r["room_type"]].append(row)
    return {k: tuple(v) for k, v in out.items()}
