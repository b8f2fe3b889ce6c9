"""The multi-channel occupancy representation {D, O_ceiling, O_floor} (paper, Method A.1).

Grid convention: cell (row i, col j) covers world
``x in [origin_x + j*cell, origin_x + (j+1)*cell)`` and ``y in [origin_y + i*cell, origin_y + (i+1)*cell)``,
so row 0 is the *lowest* y (plot with ``origin="lower"``, or flip rows for an image viewer).
The grid keeps the aspect ratio: cells are square in metres.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from questmaps.errors import InputError
from questmaps.io.atomic import atomic_path
from questmaps.io.schema import read_versioned_json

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
    """The grid that covers the XY bounding box of ``xy`` (float (N, 2) metres) padded by
    ``padding_m`` (m) on each side, with square cells of ``cell`` (m).

    The origin is snapped to a multiple of ``cell`` so grids of one scene line up; the grid keeps
    the aspect ratio of the bounding box (no per-axis scaling, unlike RoomFormer's 256 x 256).
    """
    xy = np.asarray(xy)
    if len(xy) == 0:
        raise InputError("no points to rasterise")
    if not cell > 0 or padding_m < 0:
        raise InputError(f"need cell > 0 and padding_m >= 0, got cell={cell}, padding_m={padding_m}")
    # one 1-D pass per column: min/max(axis=0) of a narrow (N, 2) view walks it row by row,
    # several times slower on millions of points
    lo = np.array([xy[:, d].min() for d in range(xy.shape[1])], np.float64) - padding_m
    hi = np.array([xy[:, d].max() for d in range(xy.shape[1])], np.float64) + padding_m
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        raise InputError("points contain NaN/inf coordinates")
    lo = np.floor(lo / cell) * cell
    # floor + 1 (not ceil) so a point exactly on the upper bound still falls inside
    w = int(np.floor((hi[0] - lo[0]) / cell)) + 1
    h = int(np.floor((hi[1] - lo[1]) / cell)) + 1
    return GridSpec(float(lo[0]), float(lo[1]), float(cell), w, h)


#: Heights (m above the level's floor) of ``Raster.band_xy``, the points the closed-door finder
#: reads (``questmaps.segment.closed_doors``): above skirting and most furniture tops, below the
#: head of a door.
DOOR_BAND_M = (0.3, 1.8)


@dataclass
class Raster:
    """The three channels of one level on ``grid``.

    density: float32 (H, W), point count per cell / max count, in [0, 1].
    o_ceiling: bool (H, W), cells with >= min_count points in the ceiling slice.
    o_floor: bool (H, W), cells with >= min_count points in the floor slice.
    level: storey index; floor_z / ceiling_z (m) as used for the slices; height_assumed is True when
    the level had no ceiling and a default height was used.
    image_size: the segmenter's input size (pixels) this raster is meant for, or None. The raster
        keeps its native cell size; the segmenter resizes (and records that in its notes).
    n_points: number of points that fell on the grid.
    band_xy: float32 (N, 2) or None: grid-frame XY (m) of the level's points in the door band
        (``DOOR_BAND_M`` above the floor), which the closed-door finder
        reads; attached by ``rasterize_scene`` (``questmaps.raster.scenes.attach_door_band``), not
        saved with the channels.
    rotation: float64 (3, 3) or None. When the scan was levelled first, ``grid`` lives in the
        levelled frame ``p_levelled = rotation @ p_world``; world XY -> pixel then goes through
        ``levelled_xy``. None means the grid is in the world frame.
    """

    density: np.ndarray
    o_ceiling: np.ndarray
    o_floor: np.ndarray
    grid: GridSpec
    level: int
    floor_z: float
    ceiling_z: float
    height_assumed: bool = False
    image_size: int | None = None
    rotation: np.ndarray | None = None
    n_points: int = 0
    band_xy: np.ndarray | None = field(default=None, repr=False, compare=False)

    def levelled_xy(self, xy: np.ndarray, z: float | None = None) -> np.ndarray:
        """World XY (n, 2) metres at height ``z`` (default: the floor) -> grid-frame XY (n, 2)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if self.rotation is None:
            return xy
        zz = np.full((len(xy), 1), self.floor_z if z is None else z)
        return (np.hstack([xy, zz]) @ self.rotation.T)[:, :2]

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
            "image_size": self.image_size,
            "n_points": self.n_points,
            "rotation": None if self.rotation is None else np.asarray(self.rotation).tolist(),
        }


# Binning runs over chunks of points small enough to stay in the CPU cache (float32 coordinates,
# int32 codes, uint8 slice bits, all in reused buffers). Codes are counted with np.bincount per
# block of points in one reused buffer: a single code array for all points would be a fresh
# allocation whose every 4 KiB page faults on first write, on every call. Sizes measured with
# benchmarks/test_raster_speed.py.
_CHUNK = 1 << 16
_BLOCK = 1 << 20


def _cell_codes(
    points: np.ndarray,
    grid: GridSpec,
    *,
    floor_z: float,
    h: float,
    ceiling_slice: tuple[float, float],
    floor_slice: tuple[float, float],
    n_slots: int = 4,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """int64 (N,) code per point: flat cell index + W * H * slice, with flat cell index =
    row * W + col and slice = (in ceiling slice) + 2 * (in floor slice).

    Slice-major codes keep the counts of the ~60% of points outside both slices in one
    cache-friendly block. Points outside the grid (or not finite) get the code n_slots * W * H:
    one extra bin that the caller drops.
    """
    n = len(points)
    w, hgt = grid.width, grid.height
    trash = n_slots * w * hgt
    out = np.empty(n, np.int64) if out is None else out[:n]
    full = [np.empty(min(n, _CHUNK), np.float32) for _ in range(3)]
    bfull = [np.empty(min(n, _CHUNK), np.uint8) for _ in range(3)]
    ifull = [np.empty(min(n, _CHUNK), np.int32) for _ in range(2)]
    ox, oy = np.float32(grid.origin_x), np.float32(grid.origin_y)
    inv = np.float32(1.0 / grid.cell)
    # slice bounds as world heights, so z is compared as it is (no per-point arithmetic)
    c0, c1 = (np.float32(floor_z + f * h) for f in ceiling_slice)
    f0, f1 = (np.float32(floor_z + f * h) for f in floor_slice)
    row_mult, slice_mult = np.int32(w), np.int32(w * hgt)
    sub, mul, ge, le, band = np.subtract, np.multiply, np.greater_equal, np.less_equal, np.bitwise_and
    vmin, vmax = np.minimum.reduce, np.maximum.reduce
    with np.errstate(invalid="ignore"):  # NaN/inf casts are masked to the trash bin below
        for s in range(0, n, _CHUNK):
            e = min(n, s + _CHUNK)
            m = e - s
            p = points[s:e]
            c, r, z = (a[:m] for a in full) if m < _CHUNK else full
            bb1, bb2, code = (a[:m] for a in bfull) if m < _CHUNK else bfull
            # continuous (col, row); z copied out of the strided rows once
            mul(sub(p[:, 0], ox, out=c), inv, out=c)
            mul(sub(p[:, 1], oy, out=r), inv, out=r)
            np.copyto(z, p[:, 2], casting="same_kind")
            inside = vmin(c) >= 0 and vmax(c) < w and vmin(r) >= 0 and vmax(r) < hgt
            mask = None if inside else ~((c >= 0) & (c < w) & (r >= 0) & (r < hgt))
            # slice bits in uint8 (bool outputs viewed as 0/1 bytes)
            ge(z, c0, out=bb1.view(bool))
            le(z, c1, out=bb2.view(bool))
            band(bb1, bb2, out=code)
            ge(z, f0, out=bb1.view(bool))
            le(z, f1, out=bb2.view(bool))
            band(bb1, bb2, out=bb1)
            bb1 += bb1
            code |= bb1
            icol, irow = (a[:m] for a in ifull) if m < _CHUNK else ifull
            np.copyto(icol, c, casting="unsafe")
            np.copyto(irow, r, casting="unsafe")
            irow *= row_mult
            irow += icol
            np.multiply(code, slice_mult, out=icol, casting="unsafe")
            o = out[s:e]
            np.add(irow, icol, out=o)  # int32 + int32 written as int64: no separate copy
            if mask is not None:
                o[mask] = trash
    return out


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
    image_size: int | None = None,
    rotation: np.ndarray | None = None,
) -> Raster:
    """Rasterise one level's points into {D, O_ceiling, O_floor}.

    points: float32 (N, 3) metres of this level (other levels already removed), finite, in a
        levelled frame (z up). float64 works too (read as float32).
    grid: the grid to use (shared by the levels of one scene); points outside it are ignored.
        When None, ``fit_grid(points, cell=cell, padding_m=padding_m)``.
    Slices are fractions of h = ceiling_z - floor_z above the floor, bounds inclusive (paper:
    ceiling [0.7, 0.9]·h, floor [0.1, 0.3]·h). Without a ceiling, h = ``default_height`` and
    ``height_assumed`` is set.
    image_size / rotation: recorded in the raster (see ``Raster``); they do not change the binning.

    The paper's Eq. 1 writes ``sum(...) >= 0``, which would mark every cell occupied; a cell is
    occupied here when it holds at least ``min_count`` slice points (default 1).

    Vectorised (no Python loop over points): float32/int32 arithmetic over cache-sized chunks
    gives each point one slice-major cell code, and ``np.bincount`` over blocks of codes counts
    all three channels at once. See ``benchmarks/test_raster_speed.py``.
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must be (N, 3), got {points.shape}")
    if min_count < 1:
        raise InputError(f"min_count must be >= 1, got {min_count}")
    for name, (lo, hi) in (("ceiling_slice", ceiling_slice), ("floor_slice", floor_slice)):
        if not 0 <= lo < hi:
            raise InputError(f"{name} must be 0 <= lo < hi, got {(lo, hi)}")
    height_assumed = ceiling_z is None
    h = default_height if ceiling_z is None else float(ceiling_z - floor_z)
    if not h > 0:
        raise InputError(f"ceiling {ceiling_z} is not above floor {floor_z}")
    if grid is None:
        grid = fit_grid(points[:, :2], cell=cell, padding_m=padding_m)
    n_cells = grid.width * grid.height
    if 4 * n_cells + 1 >= 2**31:
        raise InputError(f"grid of {grid.width} x {grid.height} cells is too large; use a bigger cell")

    n_slots = 4  # slice 0 none, 1 ceiling only, 2 floor only, 3 both (overlapping slices)
    n_codes = n_slots * n_cells + 1
    counts = None
    buf = np.empty(min(len(points), _BLOCK), np.int64)
    for s in range(0, len(points), _BLOCK):
        codes = _cell_codes(
            points[s : s + _BLOCK], grid, floor_z=float(floor_z), h=h,
            ceiling_slice=tuple(ceiling_slice), floor_slice=tuple(floor_slice), n_slots=n_slots,
            out=buf,
        )
        block = np.bincount(codes, minlength=n_codes)
        counts = block if counts is None else np.add(counts, block, out=counts)
    if counts is None:
        counts = np.zeros(n_codes, np.int64)
    n_on_grid = int(len(points) - counts[-1])
    counts = counts[: n_slots * n_cells].reshape(n_slots, grid.height, grid.width)
    in_ceiling, in_floor = counts[1] + counts[3], counts[2] + counts[3]
    total = counts.sum(axis=0)
    peak = int(total.max()) if total.size else 0
    density = (total / peak if peak > 0 else total).astype(np.float32)
    return Raster(
        density=density,
        o_ceiling=in_ceiling >= min_count,
        o_floor=in_floor >= min_count,
        grid=grid,
        level=level,
        floor_z=float(floor_z),
        ceiling_z=float(floor_z + h),
        height_assumed=height_assumed,
        image_size=image_size,
        n_points=n_on_grid,
        rotation=None if rotation is None else np.asarray(rotation, np.float64).reshape(3, 3),
    )


def save_raster(raster: Raster, path: str | Path) -> Path:
    """Write ``<path>`` (.npz with the channels) and ``<path>.json`` (metadata), atomically."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(".npz")
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(
            fh, density=raster.density, o_ceiling=raster.o_ceiling, o_floor=raster.o_floor
        )
    with atomic_path(path.with_suffix(".json")) as tmp:
        tmp.write_text(json.dumps(raster.metadata(), indent=2))
    return path


def load_raster(path: str | Path) -> Raster:
    """Read a raster written by ``save_raster`` (``<path>.npz`` + ``<path>.json``).

    Raises ``InputError`` naming the file when either is missing, unreadable, of another major
    schema version, or when the channels do not match the grid.
    """
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(".npz")
    meta_path = path.with_suffix(".json")
    for p in (path, meta_path):
        if not p.is_file():
            raise InputError("raster needs both the .npz and its .json metadata; missing", p)
    meta = read_versioned_json(meta_path, version=RASTER_SCHEMA_VERSION, what="raster")
    try:
        grid = GridSpec(**meta["grid"])
        level, floor_z, ceiling_z = int(meta["level"]), float(meta["floor_z"]), float(meta["ceiling_z"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"incomplete raster metadata ({exc.__class__.__name__}: {exc})", meta_path) from None
    try:
        with np.load(path, allow_pickle=False) as z:
            channels = {k: z[k] for k in ("density", "o_ceiling", "o_floor")}
    except (KeyError, ValueError, OSError, EOFError) as exc:
        raise InputError(f"unreadable raster ({exc.__class__.__name__}: {exc})", path) from None
    for k, v in channels.items():
        if v.shape != grid.shape:
            raise InputError(f"channel {k} has shape {v.shape}, grid says {grid.shape}", path)
    rotation = meta.get("rotation")
    return Raster(
        density=channels["density"].astype(np.float32, copy=False),
        o_ceiling=channels["o_ceiling"].astype(bool, copy=False),
        o_floor=channels["o_floor"].astype(bool, copy=False),
        grid=grid,
        level=level,
        floor_z=floor_z,
        ceiling_z=ceiling_z,
        height_assumed=bool(meta.get("height_assumed", False)),
        image_size=meta.get("image_size"),
        n_points=int(meta.get("n_points", 0)),
        rotation=None if rotation is None else np.asarray(rotation, np.float64).reshape(3, 3),
    )
