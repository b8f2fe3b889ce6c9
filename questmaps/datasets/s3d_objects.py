"""Structured3D objects: ``bbox_3d.json`` boxes, categorised by their pixels in the renderings.

``bbox_3d.json`` (millimetres) lists ``{ID, basis (3 rows = the box axes), coeffs (radii),
centroid}``; ``ID`` is the instance id of the perspective renderings' ``instance.png`` (uint16,
65535 = background), whose pixels ``semantic.png`` labels with the NYU40 set
(``questmaps/data/nyu40_labels.csv``). An object's category is the majority NYU40 label of its
pixels over all renderings; a box no rendering shows has no category and is left out, as are
structure labels (wall, floor, ceiling). Frames get instance ids ``ID + 1`` (0 = none), the
``object_id + 1`` convention of generated scenes.
"""

from __future__ import annotations

import csv
import json
from collections import Counter
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np
from shapely.geometry import Point

from questmaps.errors import InputError
from questmaps.scene import ObjectGT, RoomGT

S3D_BACKGROUND = 65535
STRUCTURE = frozenset({"wall", "floor", "ceiling"})


@lru_cache(maxsize=1)
def nyu40_names() -> dict[int, str]:
    text = resources.files("questmaps.data").joinpath("nyu40_labels.csv").read_text()
    return {int(r["id"]): r["name"] for r in csv.DictReader(text.splitlines())}


def _image(path: Path) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return np.asarray(im)
    except (UnidentifiedImageError, OSError) as exc:
        raise InputError(f"unreadable image ({exc.__class__.__name__})", path) from None


def instance_categories(scene_path: Path) -> dict[int, str]:
    """Instance id -> majority NYU40 name over the perspective renderings that have both
    ``instance.png`` and ``semantic.png``."""
    votes: dict[int, Counter] = {}
    names = nyu40_names()
    for pos in sorted((scene_path / "2D_rendering").glob("*/perspective/full/*")):
        ip, sp = pos / "instance.png", pos / "semantic.png"
        if not (ip.is_file() and sp.is_file()):
            continue
        inst, sem = _image(ip), _image(sp)
        if sem.ndim == 3:  # some releases store the label colour-coded: not readable as ids
            raise InputError("semantic.png must be single-channel NYU40 ids", sp)
        if inst.shape != sem.shape:
            raise InputError(f"instance {inst.shape} and semantic {sem.shape} sizes differ", ip)
        keep = inst != S3D_BACKGROUND
        pairs, counts = np.unique(np.stack([inst[keep], sem[keep]]).reshape(2, -1), axis=1, return_counts=True)
        for (i, s), c in zip(pairs.T, counts):
            if int(s) in names:
                votes.setdefault(int(i), Counter())[names[int(s)]] += int(c)
    return {i: c.most_common(1)[0][0] for i, c in votes.items()}


def read_s3d_objects(scene_path: Path, rooms: list[RoomGT]) -> list[ObjectGT]:
    """Objects of a scene (empty without ``bbox_3d.json``); room = the room holding the centre."""
    path = scene_path / "bbox_3d.json"
    if not path.is_file():
        return []
    try:
        items = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON ({exc.msg} at line {exc.lineno})", path) from None
    if not isinstance(items, list):
        raise InputError("bbox_3d.json must hold a list of boxes", path)
    cats = instance_categories(scene_path)
    out = []
    for k, b in enumerate(items):
        try:
            basis = np.asarray(b["basis"], np.float64).reshape(3, 3)
            half = np.abs(np.asarray(b["coeffs"], np.float64).reshape(3)) / 1000.0
            center = np.asarray(b["centroid"], np.float64).reshape(3) / 1000.0
            oid = int(b["ID"])
        except (KeyError, TypeError, ValueError):
            raise InputError(f"box {k}: needs ID, basis (3x3), coeffs (3) and centroid (3)", path) from None
        cat = cats.get(oid)
        if cat is None or cat in STRUCTURE:
            continue
        room = next((r.room_id for r in rooms if r.polygon.contains(Point(center[:2]))), -1)
        out.append(ObjectGT(oid, room, 0, cat, center, basis.T, half))
    return out


def frame_instances(pos: Path, shape: tuple[int, int]) -> np.ndarray | None:
    """A perspective rendering's instance ids + 1 (0 = background), or None without the file."""
    ip = pos / "instance.png"
    if not ip.is_file():
        return None
    inst = _image(ip)
    if inst.shape != shape:
        raise InputError(f"instance image is {inst.shape}, the depth {shape}", ip)
    return np.where(inst == S3D_BACKGROUND, 0, inst.astype(np.int64) + 1).astype(np.uint16)
