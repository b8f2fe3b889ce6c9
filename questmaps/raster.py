"""The multi-channel occupancy representation {D, O_ceiling, O_floor} (paper, Method A.1).

Grid convention: cell (row i, col j) covers world
``x in [origin_x + j*cell, origin_x + (j+1)*cell)`` and ``y in [origin_y + i*cell, origin_y + (i+1)*cell)``,
so row 0 is the *lowest* y (plot with ``origin="lower"``, or flip rows for an image viewer).
The grid keeps the aspect ratio: cells are square in metres.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from questmaps.errors import InputError
from questmaps.io.atomic import atomic_path

RASTER_SCHEMA_VERSION = "1.0"
CHANNELS = ("D", "O_ceiling", "O_floor")


@dataclass(frozen=True)
class GridSpec:
    """A square-celled 2D grid in world XY.

    origin_x, origin_y: world coordinates (m) of the lower-left corner of cell (0, 0).
    cell: cell size (m). width: number of columns (x). height: number of rows (y).
    """

    origin_x: float
    origin_y: float
    cell: float
    width: int
    height: int

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    def world_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """World XY (n, 2) metres -> continuous pixel coordinates (n, 2) as (col, row)."""
        xy = np.asarray(xy, dtype=np.float64)
        return np.stack(
            [(xy[..., 0] - self.origin_x) / self.cell, (xy[..., 1] - self.origin_y) / self.cell], -1
        )

    def pixel_to_world(self, colrow: np.ndarray) -> np.ndarray:
        """Continuous pixel coordinates (n, 2) as (col, row) -> world XY (n, 2) metres."""
        cr = np.asarray(colrow, dtype=np.float64)
        return np.stack(
            [self.origin_x + cr[..., 0] * self.cell, self.origin_y + cr[..., 1] * self.cell], -1
        )

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """World x (width,) and y (height,) of cell centres."""
        xs = self.origin_x + (np.arange(self.width) + 0.5) * self.cell
        ys = self.origin_y + (np.arange(self.height) + 0.5) * self.cell
        return xs, ys


def fit_grid(xy: np.ndarray, *, cell: float, padding_m: float) -> GridSpec:
    """The grid that covers the XY bounding box of ``xy`` padded by ``padding_m`` on each side."""
    if len(xy) == 0:
        raise InputError("no points to rasterise")
    lo = xy.min(axis=0) - padding_m
    hi = xy.max(axis=0) + padding_m
    # Snap the origin to a multiple of the cell so grids of one scene line up across levels.
    lo = np.floor(lo / cell) * cell
    w = int(np.ceil((hi[0] - lo[0]) / cell))
    h = int(np.ceil((hi[1] - lo[1]) / cell))
    return GridSpec(float(lo[0]), float(lo[1]), float(cell), max(w, 1), max(h, 1))


@dataclass
class Raster:
    """The three channels of one level on ``grid``.

    density: float32 (H, W), point count per cell / max count, in [0, 1].
    o_ceiling: bool (H, W), cells with >= min_count points in the ceiling slice.
    o_floor: bool (H, W), cells with >= min_count points in the floor slice.
    level: storey index; floor_z / ceiling_z (m) as used for the slices; height_assumed is True when
    the level had no ceiling and a default height was used.
    """

    density: np.ndarray
    o_ceiling: np.ndarray
    o_floor: np.ndarray
    grid: GridSpec
    level: int
    floor_z: float
    ceiling_z: float
    height_assumed: bool = False

    def channels(self, mode: str = "multi") -> np.ndarray:
        """float32 (C, H, W): ``multi`` -> {D, O_ceiling, O_floor}; ``single`` -> D only."""
        if mode == "single":
            return self.density[None].astype(np.float32)
        if mode != "multi":
            raise ValueError(f"unknown channel mode {mode!r} (multi|single)")
        return np.stack(
            [self.density, self.o_ceiling.astype(np.float32), self.o_floor.astype(np.float32)]
        ).astype(np.float32)

    def metadata(self) -> dict:
        return {
            "schema_version": RASTER_SCHEMA_VERSION,
            "channels": list(CHANNELS),
            "grid": asdict(self.grid),
            "level": self.level,
            "floor_z": self.floor_z,
            "ceiling_z": self.ceiling_z,
            "height_assumed": self.height_assumed,
            "row_axis": "world +y",
            "col_axis": "world +x",
        }


def rasterize(
    points: np.ndarray,
    *,
    floor_z: float,
    ceiling_z: float | None,
    level: int = 0,
    grid: GridSpec | None = None,
    cell: float = 0.05,
    padding_m: float = 0.5,
    ceiling_slice: tuple[float, float] = (0.7, 0.9),
    floor_slice: tuple[float, float] = (0.1, 0.3),
    min_count: int = 1,
    default_height: float = 2.6,
) -> Raster:
    """Rasterise one level's points into {D, O_ceiling, O_floor}.

    points: float32 (N, 3) metres of this level (other levels already removed).
    Slices are fractions of h = ceiling_z - floor_z above the floor (paper: ceiling [0.7, 0.9]·h,
    floor [0.1, 0.3]·h). Without a ceiling, h = ``default_height`` and ``height_assumed`` is set.

    The paper's Eq. 1 writes ``sum(...) >= 0``, which would mark every cell occupied; a cell is
    occupied here when it holds at least ``min_count`` slice points (default 1).
    """
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must be (N, 3), got {points.shape}")
    height_assumed = ceiling_z is None
    h = default_height if ceiling_z is None else float(ceiling_z - floor_z)
    if h <= 0:
        raise InputError(f"ceiling {ceiling_z} is not above floor {floor_z}")
    if grid is None:
        grid = fit_grid(points[:, :2], cell=cell, padding_m=padding_m)

    inv = 1.0 / grid.cell
    col = ((points[:, 0] - grid.origin_x) * inv).astype(np.int64)
    row = ((points[:, 1] - grid.origin_y) * inv).astype(np.int64)
    inside = (col >= 0) & (col < grid.width) & (row >= 0) & (row < grid.height)
    if not inside.all():
        col, row, pts_z = col[inside], row[inside], points[inside, 2]
    else:
        pts_z = points[:, 2]
    flat = row * grid.width + col
    n_cells = grid.width * grid.height

    counts = np.bincount(flat, minlength=n_cells)
    peak = counts.max() if counts.size else 0
    density = (counts / peak if peak > 0 else counts).astype(np.float32).reshape(grid.shape)

    rel = pts_z - floor_z

    def occupancy(lo_frac: float, hi_frac: float) -> np.ndarray:
        sel = (rel >= lo_frac * h) & (rel <= hi_frac * h)
        c = np.bincount(flat[sel], minlength=n_cells)
        return (c >= min_count).reshape(grid.shape)

    return Raster(
        density=density,
        o_ceiling=occupancy(*ceiling_slice),
        o_floor=occupancy(*floor_slice),
        grid=grid,
        level=level,
        floor_z=float(floor_z),
        ceiling_z=float(floor_z + h),
        height_assumed=height_assumed,
    )


def save_raster(raster: Raster, path: str | Path) -> Path:
    """Write ``<path>`` (.npz with the channels) and ``<path>.json`` (metadata), atomically."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(".npz")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(
                fh,
                density=raster.density,
                o_ceiling=raster.o_ceiling,
                o_floor=raster.o_floor,
            )
    with atomic_path(path.with_suffix(".json")) as tmp:
        tmp.write_text(json.dumps(raster.metadata(), indent=2))
    return path


def load_raster(path: str | Path) -> Raster:
    path = Path(path)
    meta_path = path.with_suffix(".json")
    if not path.is_file() or not meta_path.is_file():
        raise InputError("raster needs both the .npz and its .json metadata", path)
    meta = json.loads(meta_path.read_text())
    if str(meta.get("schema_version", "")).split(".")[0] != RASTER_SCHEMA_VERSION.split(".")[0]:
        raise InputError(f"raster schema {meta.get('schema_version')!r} not supported", meta_path)
    with np.load(path) as z:
        return Raster(
            density=z["density"],
            o_ceiling=z["o_ceiling"],
            o_floor=z["o_floor"],
            grid=GridSpec(**meta["grid"]),
            level=int(meta["level"]),
            floor_z=float(meta["floor_z"]),
            ceiling_z=float(meta["ceiling_z"]),
            height_assumed=bool(meta.get("height_assumed", False)),
        )
