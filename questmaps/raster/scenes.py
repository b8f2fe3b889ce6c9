"""Scenes -> {D, O_ceiling, O_floor} rasters, one per level, with metadata, previews and an index.

Output layout of ``rasterize_dataset``::

    <out>/
      rasters.parquet          one row per (scene, level): see RASTER_INDEX_SCHEMA
      raster_params.json       the parameters the rasters were made with
      <scene_id>/
        level_<k>.npz          density float32 (H, W), o_ceiling bool, o_floor bool
        level_<k>.json         grid (origin, cell, shape), floor/ceiling heights, ... (raster.py)
        preview.png            the three channels side by side per level, GT drawn over them

``image_size`` (the segmenter's input size) is recorded in each raster's metadata, but the raster
keeps its native cell size: resizing belongs to the segmenter, which knows whether it rescales,
pads or tiles, and the native grid keeps world <-> pixel exact for every later stage.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from rich.progress import track

from questmaps.config import RasterConfig as _R  # the defaults (written once, there)
from questmaps.errors import InputError
from questmaps.io.atomic import atomic_dir, atomic_path
from questmaps.io.scene_folder import is_scene_folder, read_scene
from questmaps.levels import level_scan, split_levels
from questmaps.raster.grid import DOOR_BAND_M, Raster, fit_grid, load_raster, rasterize, save_raster
from questmaps.scene import Scene

log = logging.getLogger(__name__)

RASTER_INDEX_SCHEMA = pa.schema(
    [
        ("scene_id", pa.string()),
        ("level", pa.int16()),
        ("floor_z", pa.float32()),
        ("ceiling_z", pa.float32()),
        ("height_assumed", pa.bool_()),
        ("levels_source", pa.string()),  # "scene" (given) or "estimated"
        ("tilt_deg", pa.float32()),  # levelling rotation applied before rasterising
        ("cell", pa.float32()),
        ("origin_x", pa.float64()),
        ("origin_y", pa.float64()),
        ("width", pa.int32()),
        ("height", pa.int32()),
        ("n_points", pa.int64()),
        ("raster_path", pa.string()),  # relative to the output folder, POSIX separators
        ("preview_path", pa.string()),  # null without preview
    ]
)


#: The largest raster (cells per level) a map is made of: 4 M cells is 100 m x 100 m at 0.05 m
#: (generated office floors reach 80 m x 60 m, 1.9 M cells). Beyond it the segmenter's per-instance
#: masks alone would take gigabytes, so such floors are refused with a message instead.
MAX_LEVEL_CELLS = _R.max_cells


def check_grid_size(grid, *, max_cells: int = MAX_LEVEL_CELLS, source=None) -> None:
    """Raise ``InputError`` (one line, naming ``source``) when ``grid`` has more than
    ``max_cells`` cells: the floor's extent, the cell count and what to do."""
    n = grid.width * grid.height
    if n <= max_cells:
        return
    w_m, h_m = grid.width * grid.cell, grid.height * grid.cell
    side = (max_cells**0.5) * grid.cell
    raise InputError(
        f"the scan spans {w_m:.0f} m x {h_m:.0f} m ({grid.width} x {grid.height} cells of "
        f"{grid.cell:g} m, {n / 1e6:.1f} M cells); a level may have at most {max_cells / 1e6:.1f} M "
        f"cells (about {side:.0f} m x {side:.0f} m at this cell): crop the scan to one building "
        f"(stray far points widen it too) or map with a larger raster cell",
        source,
    )


def rasterize_scene(
    scene: Scene,
    *,
    cell: float = _R.cell,
    padding_m: float = _R.padding_m,
    min_count: int = _R.min_count,
    ceiling_slice: tuple[float, float] = _R.ceiling_slice,
    floor_slice: tuple[float, float] = _R.floor_slice,
    default_height: float = _R.default_height,
    image_size: int | None = None,
    level_tilt: bool = _R.level_tilt,
    max_cells: int = MAX_LEVEL_CELLS,
    door_band: bool = True,
) -> list[Raster]:
    """One raster per level of ``scene``, lowest level first, all on one grid (so they align).

    Levels: ``scene.levels`` when the scene has them (its frame is then taken as level);
    otherwise the scan is levelled and its levels are estimated (``questmaps.levels.level_scan``;
    no levelling unless ``level_tilt``); the rasters then record the levelling rotation.
    max_cells: the largest grid (cells per level) mapped; a larger floor raises ``InputError``
    before anything is allocated (see ``check_grid_size``).
    cell / padding_m (m), min_count, ceiling_slice / floor_slice (fractions of h),
    default_height (m, for levels without a ceiling): see ``questmaps.raster.grid.rasterize``.
    image_size: recorded in each raster's metadata only (see the module docstring).
    door_band: attach each level's door-band points (``attach_door_band``; training sets, which
        only need the channels, leave them out).
    """
    if len(scene.points) == 0:
        raise InputError(f"scene {scene.scene_id!r} has no points")
    points, rotation = scene.points, None
    levels = sorted(scene.levels, key=lambda lv: lv.floor_z)
    if not levels:
        points, rot, levels = level_scan(points, level_tilt=level_tilt)
        rotation = None if np.allclose(rot, np.eye(3)) else rot
    grid = fit_grid(points[:, :2], cell=cell, padding_m=padding_m)
    check_grid_size(grid, max_cells=max_cells, source=scene.meta.get("source"))
    # one level: all points, no index copy (a 20 M-point scan would be copied whole)
    parts = [slice(None)] if len(levels) == 1 else split_levels(points, levels)
    rasters = []
    for lv, idx in zip(levels, parts, strict=True):
        rasters.append(
            rasterize(
                points[idx], floor_z=lv.floor_z, ceiling_z=lv.ceiling_z, level=lv.index, grid=grid,
                ceiling_slice=tuple(ceiling_slice), floor_slice=tuple(floor_slice),
                min_count=min_count, default_height=default_height, image_size=image_size,
                rotation=rotation,
            )
        )
    if door_band:
        attach_door_band(rasters, points, levelled=True)
    return rasters


#: The most door-band points a level keeps (a regular subsample beyond it): 4 M points are 32 MB.
MAX_BAND_POINTS = 4_000_000


def attach_door_band(rasters: list[Raster], points: np.ndarray, *, levelled: bool = False,
                     max_points: int = MAX_BAND_POINTS) -> list[Raster]:
    """Set each raster's ``band_xy``: the grid-frame XY (float32, m) of the points ``DOOR_BAND_M``
    above its floor, which the closed-door finder reads (``questmaps.segment.closed_doors``).

    points: float (N, 3), the scan the rasters were made from: in the world frame (turned by each
    raster's ``rotation``), or already in the grid frame when ``levelled``. Beyond ``max_points``
    a level keeps a regular subsample. Returns ``rasters`` (changed in place)."""
    chunk = 2_000_000  # points compared at a time: no scan-sized temporaries
    for r in rasters:
        turn = None if levelled or r.rotation is None else np.asarray(r.rotation, np.float64)
        lo, hi = r.floor_z + DOOR_BAND_M[0], r.floor_z + DOOR_BAND_M[1]

        def in_band(k0: int, _turn=turn, _lo=lo, _hi=hi) -> np.ndarray:
            p = points[k0:k0 + chunk]
            z = p[:, 2] if _turn is None else p @ _turn[2]
            return np.flatnonzero((z > _lo) & (z < _hi)) + k0

        starts = range(0, len(points), chunk)
        # a large scan is read twice (count, then select with the stride) rather than holding
        # every band index at once
        total = sum(len(in_band(k0)) for k0 in starts) if len(points) > max_points else 0
        stride = max(int(np.ceil(total / max_points)), 1)
        parts = []
        for k0 in starts:
            sel = in_band(k0)[::stride]
            xy = points[sel, :2] if turn is None else points[sel] @ turn[:2].T
            parts.append(np.asarray(xy, np.float32))
        r.band_xy = np.concatenate(parts) if parts else np.zeros((0, 2), np.float32)
    return rasters


def _scene_dirs(scenes_dir: Path) -> list[Path]:
    if not scenes_dir.exists():
        raise InputError("folder not found", scenes_dir)
    if is_scene_folder(scenes_dir):
        return [scenes_dir]
    if not scenes_dir.is_dir():
        raise InputError("not a folder", scenes_dir)
    found = sorted(p for p in scenes_dir.iterdir() if p.is_dir() and is_scene_folder(p))
    if not found:
        raise InputError("no scene folders (folders with a scene.json) found", scenes_dir)
    return found


def _tilt_deg(raster: Raster) -> float:
    if raster.rotation is None:
        return 0.0
    return float(np.degrees(np.arccos(np.clip(raster.rotation[2, 2], -1.0, 1.0))))


def rasterize_dataset(
    scenes_dir: str | Path,
    *,
    out: str | Path | None = None,
    preview: bool = True,
    cell: float = _R.cell,
    padding_m: float = _R.padding_m,
    min_count: int = _R.min_count,
    ceiling_slice: tuple[float, float] = _R.ceiling_slice,
    floor_slice: tuple[float, float] = _R.floor_slice,
    default_height: float = _R.default_height,
    image_size: int | None = None,
    level_tilt: bool = _R.level_tilt,
    max_cells: int = MAX_LEVEL_CELLS,
) -> pd.DataFrame:
    """Rasterise a scene folder, or every scene folder inside ``scenes_dir``.

    out: output folder (default ``<scenes_dir>/rasters``); layout in the module docstring. Each
    scene's folder is written atomically and replaced whole on a rerun. Returns the index table
    (the rows of ``<out>/rasters.parquet``, RASTER_INDEX_SCHEMA). Other keywords: see
    ``rasterize_scene``. Raises ``InputError`` naming the first unreadable scene folder.
    """
    scenes_dir = Path(scenes_dir)
    dirs = _scene_dirs(scenes_dir)
    out = Path(out) if out is not None else scenes_dir / "rasters"
    params = {
        "cell": cell, "padding_m": padding_m, "min_count": min_count,
        "ceiling_slice": list(ceiling_slice), "floor_slice": list(floor_slice),
        "default_height": default_height, "image_size": image_size, "level_tilt": level_tilt,
    }
    rows: list[dict] = []
    seen: set[str] = set()
    for scene_dir in track(dirs, description="rasterising scenes"):
        scene = read_scene(scene_dir)
        sid = scene.scene_id
        if not sid or "/" in sid or "\\" in sid or sid in (".", ".."):
            raise InputError(f"scene_id {sid!r} cannot name a folder", scene_dir / "scene.json")
        if sid in seen:
            raise InputError(f"duplicate scene_id {sid!r}", scene_dir / "scene.json")
        seen.add(sid)
        rasters = rasterize_scene(
            scene, cell=cell, padding_m=padding_m, min_count=min_count,
            ceiling_slice=ceiling_slice, floor_slice=floor_slice, default_height=default_height,
            image_size=image_size, level_tilt=level_tilt, max_cells=max_cells, door_band=False,
        )
        source = "scene" if scene.levels else "estimated"
        with atomic_dir(out / sid) as tmp:
            for r in rasters:
                save_raster(r, tmp / f"level_{r.level}.npz")
            if preview:
                from questmaps.viz.raster_preview import save_raster_preview

                save_raster_preview(tmp / "preview.png", rasters, scene)
        for r in rasters:
            rows.append(
                {
                    "scene_id": sid, "level": r.level, "floor_z": r.floor_z,
                    "ceiling_z": r.ceiling_z, "height_assumed": r.height_assumed,
                    "levels_source": source, "tilt_deg": _tilt_deg(r), "cell": r.grid.cell,
                    "origin_x": r.grid.origin_x, "origin_y": r.grid.origin_y,
                    "width": r.grid.width, "height": r.grid.height, "n_points": r.n_points,
                    "raster_path": f"{sid}/level_{r.level}.npz",
                    "preview_path": f"{sid}/preview.png" if preview else None,
                }
            )
    table = pa.Table.from_pylist(rows, schema=RASTER_INDEX_SCHEMA)
    with atomic_path(out / "rasters.parquet") as tmp:
        pq.write_table(table, tmp)
    with atomic_path(out / "raster_params.json") as tmp:
        tmp.write_text(json.dumps(params, indent=2, sort_keys=True))
    log.info("rasterised %d scenes (%d levels) into %s", len(dirs), len(rows), out)
    return table.to_pandas()


def read_scene_rasters(rasters_dir: str | Path, scene_id: str) -> list[Raster]:
    """The level rasters ``rasterize_dataset`` wrote for ``scene_id`` under ``rasters_dir``
    (``<rasters_dir>/<scene_id>/level_*.npz``), lowest level first. None there is an
    ``InputError`` naming the folder: the rasterize stage has not run for this scene."""
    folder = Path(rasters_dir) / scene_id
    found = sorted(folder.glob("level_*.npz"), key=lambda p: int(p.stem.split("_")[1]))
    if not found:
        raise InputError("no level rasters for this scene (run the rasterize stage)", folder)
    return [load_raster(p) for p in found]
