"""A Matterport3D scan folder -> a questmaps Scene (points, levels, GT rooms, doorways, objects).

Expected layout (as the official ZIPs unpack; ``<root>`` may also be ``v1/scans``)::

    <root>/<scan>/house_segmentations/<scan>.house     regions, portals, objects, levels
    <root>/<scan>/region_segmentations/region<i>.ply   per-region meshes (preferred), or
    <root>/<scan>/house_segmentations/<scan>.ply       the whole house mesh
    <root>/<scan>/undistorted_camera_parameters/<scan>.conf + undistorted_{color,depth}_images/

Points: every mesh sampled uniformly at ``density`` points per m2. Levels: one per L record,
lowest first; a level's floor is the median floor (R pz) of its regions and its ceiling the
median of their tops (pz + height), the L box where it has no regions. Rooms: every region with a
floor outline (room id = region index); non-room codes get the label ``unlabeled`` and their code
is kept in ``meta["region_codes"]``. Transitions: the door annotations of the scan when a file
exists (``door_annotations``), else the portals. Objects: O records with an mpcat40 class that
is not structure (wall/floor/ceiling/void/misc/objects/unlabeled).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from questmaps.datasets.door_annotations import (
    annotation_path,
    annotation_problems,
    annotations_to_transitions,
    derive_annotations,
    read_annotations,
)
from questmaps.datasets.matterport3d import NON_OBJECT_MPCAT40, MPHouse, read_house
from questmaps.datasets.mesh_sampling import sample_mesh
from questmaps.datasets.mp3d_checks import check_house
from questmaps.errors import InputError
from questmaps.scene import Level, ObjectGT, RoomGT, Scene

_REGION_PLY = re.compile(r"region(\d+)\.ply$")


def list_mp3d_scans(root: str | Path) -> list[str]:
    """Scan ids under ``root``: folders holding ``house_segmentations/<id>.house``."""
    root = _scans_root(root)
    return sorted(p.name for p in root.iterdir()
                  if p.is_dir() and (p / "house_segmentations" / f"{p.name}.house").is_file())


def _scans_root(root: str | Path) -> Path:
    root = Path(root)
    if not root.is_dir():
        raise InputError("Matterport3D folder not found", root)
    for sub in ("v1/scans", "scans"):
        if (root / sub).is_dir():
            return root / sub
    return root


def scan_dir(root: str | Path, scan: str) -> Path:
    d = _scans_root(root) / scan
    if not (d / "house_segmentations" / f"{scan}.house").is_file():
        raise InputError(f"no house_segmentations/{scan}.house for scan {scan!r}", d)
    return d


def house_levels(house: MPHouse) -> tuple[list[Level], dict[int, int]]:
    """Levels lowest first (index 0..n-1) and the map .house level index -> that index."""
    by_level: dict[int, list] = {}
    for r in house.regions:
        by_level.setdefault(r.level, []).append(r)
    raw = []
    for lv in house.levels:
        regs = [r for r in by_level.get(lv.index, []) if r.polygon is not None]
        if regs:
            floor = float(np.median([r.center[2] for r in regs]))
            ceiling = float(np.median([r.center[2] + r.height for r in regs]))
        else:
            floor, ceiling = lv.floor_z, lv.ceiling_z
        raw.append((floor, ceiling if ceiling is not None and ceiling > floor else None, lv.index))
    raw.sort()
    levels = [Level(i, f, c) for i, (f, c, _) in enumerate(raw)]
    return levels, {old: i for i, (_, _, old) in enumerate(raw)}


def _meshes(scan_path: Path, scan: str) -> list[tuple[Path, int | None]]:
    """Mesh files and the region each covers (None: the whole house)."""
    regions = scan_path / "region_segmentations"
    found = []
    if regions.is_dir():
        for p in sorted(regions.iterdir()):
            m = _REGION_PLY.search(p.name)
            if m:
                found.append((p, int(m.group(1))))
    if found:
        return found
    house_ply = scan_path / "house_segmentations" / f"{scan}.ply"
    if house_ply.is_file():
        return [(house_ply, None)]
    raise InputError(f"no mesh: neither region_segmentations/region<i>.ply nor "
                     f"house_segmentations/{scan}.ply", scan_path)


def sample_scan_points(scan_path: Path, scan: str, *, density: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray | None]:
    """Points (float32 (N, 3) m) and colours (uint8 (N, 3) or None) of the scan's meshes."""
    pts, cols = [], []
    for k, (mesh, _) in enumerate(_meshes(scan_path, scan)):
        s = sample_mesh(mesh, density=density, seed=seed + k)
        pts.append(s.points)
        cols.append(s.colors)
    colors = None if any(c is None for c in cols) else np.concatenate(cols)
    return np.concatenate(pts).astype(np.float32), colors


def mp3d_scene(house: MPHouse, points: np.ndarray, colors: np.ndarray | None, *,
               annotations: dict | None = None, scene_id: str | None = None) -> Scene:
    """The Scene of a parsed house with the given points (see the module docstring)."""
    levels, level_map = house_levels(house)
    region_level = {r.index: level_map.get(r.level, 0) for r in house.regions}
    rooms = [RoomGT(r.index, region_level[r.index], r.label, r.polygon)
             for r in house.regions if r.polygon is not None]
    room_level = {r.room_id: r.level for r in rooms}
    doc = annotations if annotations is not None else derive_annotations(house)
    transitions = annotations_to_transitions(doc, room_level=room_level)
    objects = []
    for o in house.objects:
        if o.mpcat40 in NON_OBJECT_MPCAT40:
            continue
        room = o.region if o.region in room_level else -1
        objects.append(ObjectGT(o.index, room, region_level.get(o.region, 0), o.mpcat40,
                                o.center.astype(np.float64), o.axes.astype(np.float64),
                                o.half_extents.astype(np.float64)))
    meta = {
        "source": "matterport3d",
        "scan": house.name,
        "region_codes": {str(r.index): r.code for r in house.regions if r.polygon is not None},
        "transitions_source": "annotations" if annotations is not None else "portals",
        "annotations_revision": None if annotations is None else int(annotations.get("revision", 1)),
    }
    return Scene(scene_id=scene_id or house.name, points=points, colors=colors, levels=levels,
                 rooms=rooms, transitions=transitions, objects=objects, meta=meta)


def _scan_annotations(house: MPHouse, scan: str, annotations_dir: str | Path | None) -> dict | None:
    """The checked door annotations of a scan, or None when it has no file."""
    if annotations_dir is None or not annotation_path(annotations_dir, scan).is_file():
        return None
    ann_file = annotation_path(annotations_dir, scan)
    doc = read_annotations(ann_file)
    known = {r.index: r.level for r in house.regions if r.polygon is not None}
    problems = annotation_problems(doc, known_regions=known)
    if doc["scan"] != scan:
        problems.insert(0, f"annotations are of scan {doc['scan']!r}, not {scan!r}")
    if problems:
        raise InputError(problems[0], ann_file)
    return doc


def _read_checked_house(root: str | Path, scan: str) -> tuple[Path, MPHouse]:
    d = scan_dir(root, scan)
    house_file = d / "house_segmentations" / f"{scan}.house"
    house = read_house(house_file)
    check_house(house_file)
    return d, house


def load_mp3d_scan(root: str | Path, scan: str, *, density: float, annotations_dir: str | Path | None = None,
                   seed: int = 0) -> Scene:
    """Read, check and sample one scan into a Scene (its frames are converted separately)."""
    d, house = _read_checked_house(root, scan)
    doc = _scan_annotations(house, scan, annotations_dir)
    points, colors = sample_scan_points(d, scan, density=density, seed=seed)
    scene = mp3d_scene(house, points, colors, annotations=doc, scene_id=scan)
    if doc is not None:
        scene.meta["annotations_file"] = annotation_path(annotations_dir, scan).name
    return scene


def refresh_transitions(root: str | Path, scan: str, folder: str | Path, *,
                        annotations_dir: str | Path | None) -> dict:
    """Rewrite the transitions of an imported scan's scene folder from its current door
    annotations (or portals), leaving points and frames as they are. Returns the meta fields
    that changed (``transitions_source``, ``annotations_revision``, ``annotations_file``) and
    ``n_transitions``."""
    import json

    import pyarrow.parquet as pq

    from questmaps.io.atomic import atomic_path
    from questmaps.io.scene_folder import transitions_table

    _, house = _read_checked_house(root, scan)
    doc = _scan_annotations(house, scan, annotations_dir)
    scene = mp3d_scene(house, np.zeros((0, 3), np.float32), None, annotations=doc, scene_id=scan)
    folder = Path(folder)
    with atomic_path(folder / "transitions.parquet") as tmp:
        pq.write_table(transitions_table(scene.transitions), tmp)
    changed = {k: scene.meta[k] for k in ("transitions_source", "annotations_revision")}
    changed["annotations_file"] = annotation_path(annotations_dir, scan).name if doc is not None else None
    meta_doc = json.loads((folder / "scene.json").read_text())
    meta_doc["meta"] |= changed
    with atomic_path(folder / "scene.json") as tmp:
        tmp.write_text(json.dumps(meta_doc, indent=2, sort_keys=True))
    return changed | {"n_transitions": len(scene.transitions)}


def house_to_scene(house: MPHouse, *, scene_id: str | None = None) -> Scene:
    """The GT of a house as a Scene without points: ``mp3d_scene`` (levels lowest first, rooms,
    portal doorways, mpcat40 objects) with an empty cloud. The importer
    (``questmaps.datasets.importer``) adds the mesh samples and door annotations."""
    return mp3d_scene(house, np.zeros((0, 3), np.float32), None, scene_id=scene_id)
