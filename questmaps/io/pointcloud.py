"""Point-cloud files -> float32 (N, 3) metres, z up (+ optional uint8 (N, 3) RGB).

Readers: ``.ply`` / ``.pcd`` (open3d), ``.npy`` / ``.npz`` (numpy), ``.xyz`` / ``.txt`` / ``.pts``
(text, whitespace or comma separated, ``x y z [r g b]``). Every problem with the input raises
``InputError`` naming the file: missing, unreadable or corrupt, empty, NaN/inf coordinates,
2D-only data, millimetre scale (refused unless converted) and scans whose up axis is not z.
"""

from __future__ import annotations

import logging
import re
import zipfile
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd

from questmaps.errors import InputError
from questmaps.io.atomic import atomic_path

log = logging.getLogger(__name__)

Units = Literal["auto", "m", "mm"]

READ_SUFFIXES = (".ply", ".pcd", ".npy", ".npz", ".xyz", ".txt", ".pts")
WRITE_SUFFIXES = (".ply", ".npz", ".xyz")

# Millimetre detection: no building storey stack is 1 km tall, and a scan that is also more than
# 200 units wide is a building measured in millimetres (a 5 m room reads 5000).
MM_MIN_XY_EXTENT = 200.0
MM_MIN_HEIGHT_RANGE = 1000.0

# Up-axis check: share of points in the two strongest planar bands of an axis (see _plane_share).
UP_AXIS_BIN_M = 0.02
UP_AXIS_MIN_RATIO = 0.5


def read_points(
    path: str | Path,
    *,
    units: Units = "auto",
    allow_mm_conversion: bool = False,
    check_up_axis: bool = True,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a point cloud file.

    Returns ``points`` float32 (N, 3) in metres (world frame, z up) and ``colors`` uint8 (N, 3)
    RGB, or None when the file has no colours.

    units: ``"m"`` trusts the file; ``"mm"`` divides by 1000; ``"auto"`` detects millimetre
        scale (xy extent > 200 and height range > 1000 units) and refuses it with a message that
        suggests ``--units mm``, unless ``allow_mm_conversion`` is True, in which case it converts
        and logs a warning.
    check_up_axis: refuse scans whose floor/ceiling peaks lie along x or y instead of z.

    Colours: open3d's float [0, 1] colours are scaled to 0..255. In ``.npy`` arrays and text
    files, columns 3..5 are RGB when there are exactly 6 columns and 4..6 (after an intensity
    column, the Leica ``.pts`` layout) when there are 7; other extra columns are ignored.
    """
    path = Path(path)
    if units not in ("auto", "m", "mm"):
        raise InputError(f"unknown units {units!r} (auto|m|mm)", path)
    if not path.exists():
        raise InputError("file not found", path)
    if not path.is_file():
        raise InputError("not a file", path)
    suffix = path.suffix.lower()
    if suffix not in READ_SUFFIXES:
        raise InputError(f"unsupported point-cloud format {suffix!r} ({', '.join(READ_SUFFIXES)})", path)
    if path.stat().st_size == 0:
        raise InputError("empty file", path)
    if suffix in (".ply", ".pcd"):
        points, colors = _read_open3d(path)
    elif suffix == ".npy":
        points, colors = _read_npy(path)
    elif suffix == ".npz":
        points, colors = _read_npz(path)
    else:
        points, colors = _split_columns(_read_text(path), path)
    points = _check_points(points, path)
    points = _apply_units(points, path, units=units, allow_mm_conversion=allow_mm_conversion)
    if check_up_axis:
        _check_up_axis(points, path)
    return points, colors


def write_points(path: str | Path, points: np.ndarray, colors: np.ndarray | None = None) -> Path:
    """Write float32 (N, 3) metres (+ uint8 (N, 3) RGB) as ``.ply`` (binary), ``.npz`` or ``.xyz``.

    The file appears atomically. Returns ``path``.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in WRITE_SUFFIXES:
        raise InputError(f"cannot write {suffix!r} ({', '.join(WRITE_SUFFIXES)})", path)
    points = np.asarray(points, dtype=np.float32)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must be (N, 3), got {points.shape}", path)
    if colors is not None:
        colors = np.asarray(colors)
        if colors.shape != points.shape:
            raise InputError(f"colors {colors.shape} do not match points {points.shape}", path)
        colors = colors.astype(np.uint8)
    with atomic_path(path) as tmp:
        if suffix == ".ply":
            _write_ply(tmp, points, colors)
        elif suffix == ".npz":
            arrays = {"points": points} | ({} if colors is None else {"colors": colors})
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
        else:
            table = pd.DataFrame(points.astype(np.float64), columns=["x", "y", "z"])
            if colors is not None:
                table[["r", "g", "b"]] = colors.astype(np.int64)
            table.to_csv(tmp, sep=" ", header=False, index=False, float_format="%.6f")
    return path


# --- readers -------------------------------------------------------------------------------


def _read_open3d(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    with path.open("rb") as f:
        head = f.read(4096)
    if path.suffix.lower() == ".ply" and not head.startswith(b"ply"):
        raise InputError("not a PLY file (header does not start with 'ply')", path)
    if path.suffix.lower() == ".pcd" and b"FIELDS" not in head.upper():
        raise InputError("not a PCD file (no FIELDS header line)", path)
    _check_not_truncated(path, head)
    if path.suffix.lower() == ".ply":
        fast = _read_binary_ply(path, head)
        if fast is not None:
            return fast
    from questmaps.o3d import o3d

    # open3d reports parse failures on stderr and returns an empty cloud; check the result.
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        cloud = o3d.io.read_point_cloud(str(path))
    points = np.asarray(cloud.points)  # float64; _check_points casts (and catches overflow)
    if len(points) == 0:
        raise InputError("no points could be read (corrupt or empty point cloud)", path)
    colors = None
    if cloud.has_colors():
        colors = np.clip(np.rint(np.asarray(cloud.colors) * 255.0), 0, 255).astype(np.uint8)
    return points, colors


_TYPE_BYTES = {
    "char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2,
    "uint16": 2, "int": 4, "uint": 4, "float": 4, "int32": 4, "uint32": 4, "float32": 4,
    "double": 8, "float64": 8,
}


_PLY_DTYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "<i2", "int16": "<i2",
    "ushort": "<u2", "uint16": "<u2", "int": "<i4", "int32": "<i4", "uint": "<u4", "uint32": "<u4",
    "float": "<f4", "float32": "<f4", "double": "<f8", "float64": "<f8",
}


def _read_binary_ply(path: Path, head: bytes) -> tuple[np.ndarray, np.ndarray | None] | None:
    """The common PLY layout read straight into numpy (no open3d import, no float64 copy):
    binary little-endian, the vertex element first, scalar properties with x, y, z and
    optionally uchar red, green, blue. None for anything else (open3d reads it)."""
    text = head.decode("latin-1")
    end = text.find("end_header")
    if end < 0 or "format binary_little_endian" not in text[:end]:
        return None
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    for words in (line.split() for line in text[:end].splitlines()):
        if words[:1] == ["element"] and len(words) == 3:
            elements.append((words[1], int(words[2]), []))
        elif words[:1] == ["property"] and elements:
            if len(words) != 3 or words[1] not in _PLY_DTYPES:
                return None  # list properties (faces) or unknown types
            elements[-1][2].append((words[2], _PLY_DTYPES[words[1]]))
    if not elements or elements[0][0] != "vertex":
        return None
    _, count, props = elements[0]
    names = [n for n, _ in props]
    if len(set(names)) != len(names) or not {"x", "y", "z"} <= set(names):
        return None
    rgb = ("red", "green", "blue")
    has_rgb = all(c in names for c in rgb)
    if has_rgb and any(dict(props)[c] != "u1" for c in rgb):
        return None  # float colours: open3d's scaling
    rows = np.fromfile(path, dtype=np.dtype(props), count=count, offset=text.index("\n", end) + 1)
    if len(rows) < count:
        return None
    points = np.stack([rows["x"], rows["y"], rows["z"]], axis=-1)
    colors = np.stack([rows[c] for c in rgb], axis=-1).astype(np.uint8) if has_rgb else None
    return points, colors


def _check_not_truncated(path: Path, head: bytes) -> None:
    """A truncated PLY/PCD: the file ends before the points its header declares.

    open3d fills what it could not read and only prints an error, so this is checked here.
    Binary: the byte size up to the end of the vertex data (PLY; elements before the vertices
    need fixed-size rows) or POINTS x row size (PCD). ASCII: the number of data lines.
    """
    text = head.decode("latin-1")
    ply = path.suffix.lower() == ".ply"
    declared, need = _ply_vertex_extent(text) if ply else _pcd_extent(text)
    if need is not None:
        short = need > path.stat().st_size
    elif declared:  # ASCII: one point per line after the header
        marker = b"end_header" if ply else b"\nDATA"
        if marker not in head:  # a header longer than what was read: no check
            return
        start = head.find(b"\n", head.find(marker) + 1) + 1
        short = start > 0 and _count_lines(path, start) < declared
    else:
        return
    if short:
        raise InputError(f"corrupt: the header declares {declared} points, the file ends before them", path)


def _count_lines(path: Path, start: int, chunk: int = 1 << 24) -> int:
    """Lines from byte ``start`` to the end (a last line without newline counts), read in chunks."""
    n, last = 0, b"\n"
    with path.open("rb") as f:
        f.seek(start)
        while block := f.read(chunk):
            n += block.count(b"\n")
            last = block[-1:]
    return n + (last != b"\n")


def _ply_vertex_extent(text: str) -> tuple[int, int | None]:
    """(vertex count, byte offset where the vertex data ends or None) of a PLY header.

    ASCII files whose first element is the vertices give (count, None); (0, None) when the
    header does not allow a check."""
    end = text.find("end_header")
    if end < 0:
        return 0, None
    ascii_format = "format ascii" in text[:end]
    offset = text.index("\n", end) + 1
    elements: list[list] = []  # [name, count, row bytes or None when rows vary]
    for words in (line.split() for line in text[:end].splitlines()):
        if words[:1] == ["element"] and len(words) == 3:
            elements.append([words[1], int(words[2]), 0])
        elif words[:1] == ["property"] and elements and elements[-1][2] is not None:
            elements[-1][2] = None if words[1] not in _TYPE_BYTES else elements[-1][2] + _TYPE_BYTES[words[1]]
    for name, count, row in elements:
        if name == "vertex" and ascii_format and elements[0][0] == "vertex":
            return count, None  # checked by counting lines
        if row is None or ascii_format:
            return 0, None
        if name == "vertex":
            return count, offset + count * row
        offset += count * row
    return 0, None


def _pcd_extent(text: str) -> tuple[int, int | None]:
    """(point count, byte offset where the data ends or None) of a PCD header (None: ASCII)."""
    fields = {}
    for line in text.splitlines()[:20]:
        key, _, value = line.strip().partition(" ")
        fields.setdefault(key, value)
        if key == "DATA":
            break
    data_kind = fields.get("DATA", "").strip()
    if data_kind == "ascii" and fields.get("POINTS", "").strip().isdigit():
        return int(fields["POINTS"]), None  # checked by counting lines
    if data_kind != "binary":
        return 0, None
    try:
        sizes = [int(v) for v in fields["SIZE"].split()]
        counts = [int(v) for v in fields.get("COUNT", " ".join(["1"] * len(sizes))).split()]
        n = int(fields["POINTS"])
        start = text.index("\n", text.index("DATA binary")) + 1
    except (KeyError, ValueError):
        return 0, None
    return n, start + n * sum(a * b for a, b in zip(sizes, counts, strict=False))


def _load_numpy(path: Path):
    try:
        return np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(f"unreadable numpy file ({exc.__class__.__name__}: {exc})", path) from None


def _read_npy(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    arr = _load_numpy(path)
    return _split_columns(arr, path)


def _read_npz(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    try:
        z = _load_numpy(path)
        names = list(z.files)
        if "points" in names:
            pts = z["points"]
        else:
            cands = [n for n in names if z[n].ndim == 2 and z[n].shape[1] >= 3]
            if not cands:
                shapes = ", ".join(f"{n}{z[n].shape}" for n in names) or "no arrays"
                raise InputError(f"no 'points' array and no (N, >=3) array ({shapes})", path)
            pts = z[cands[0]]
        colors = None
        for key in ("colors", "rgb"):
            if key in names:
                colors = _as_colors(z[key], path)
                break
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:  # a truncated member fails on access
        raise InputError(f"unreadable npz file ({exc.__class__.__name__}: {exc})", path) from None
    if colors is not None:
        if colors.shape[0] != len(pts):
            raise InputError(f"colors {colors.shape} do not match points {pts.shape}", path)
        pts, _ = _split_columns(pts, path)
        return pts, colors
    return _split_columns(pts, path)


_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf)$", re.IGNORECASE)


def _read_text(path: Path) -> np.ndarray:
    """Numbers of a text cloud as float64 (N, C). Skips '#'/'//' comments, a count line, a header."""
    try:
        with open(path, encoding="utf-8", errors="strict") as fh:
            first_lines = [fh.readline() for _ in range(8)]
    except UnicodeDecodeError:
        raise InputError("not a text point cloud (binary content)", path) from None
    skip = 0
    sep = r"\s+"
    for line in first_lines:
        stripped = line.strip()
        if not stripped or stripped.startswith(("#", "//")):
            skip += 1
            continue
        tokens = [t for t in re.split(r"[\s,]+", stripped) if t]
        if len(tokens) == 1 or not all(_NUMBER.match(t) for t in tokens):
            skip += 1  # a point-count line (.pts) or a column header
            continue
        sep = "," if "," in stripped else r"\s+"
        break
    else:
        raise InputError("no numeric rows found", path)
    try:
        table = pd.read_csv(
            path, sep=sep, header=None, skiprows=skip, comment="#", dtype=np.float64, engine="c"
        )
    except pd.errors.EmptyDataError:
        raise InputError("no numeric rows found", path) from None
    except (ValueError, pd.errors.ParserError) as exc:
        msg = str(exc).splitlines()[0][:120]
        raise InputError(f"unparseable text point cloud ({msg})", path) from None
    arr = table.to_numpy(dtype=np.float64)
    if arr.size and np.isnan(arr).all(axis=0).any():
        arr = arr[:, ~np.isnan(arr).all(axis=0)]  # a trailing separator makes an empty column
    return arr


def _split_columns(arr: np.ndarray, path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    arr = np.asarray(arr)
    if arr.dtype.kind not in "fiu":
        raise InputError(f"point array has non-numeric dtype {arr.dtype}", path)
    if arr.ndim != 2:
        raise InputError(f"point array must be 2D (N, >=3), got shape {arr.shape}", path)
    if arr.shape[0] == 0:
        raise InputError("no points", path)
    if arr.shape[1] == 2:
        raise InputError("2D-only data (2 columns): a 3D scan needs x y z", path)
    if arr.shape[1] < 3:
        raise InputError(f"need x y z columns, got {arr.shape[1]}", path)
    colors = None
    if arr.shape[1] == 6:
        colors = _as_colors(arr[:, 3:6], path)
    elif arr.shape[1] == 7:
        colors = _as_colors(arr[:, 4:7], path)
    return arr[:, :3], colors


def _as_colors(values: np.ndarray, path: Path) -> np.ndarray:
    """RGB as uint8 (N, 3); floats all within [0, 1] are taken as unit-scaled colours."""
    values = np.asarray(values)
    if values.ndim != 2 or values.shape[1] != 3:
        raise InputError(f"colors must be (N, 3), got {values.shape}", path)
    if values.dtype == np.uint8:
        return values
    v = values.astype(np.float64)
    if not np.isfinite(v).all():
        raise InputError("colors contain NaN/inf", path)
    if v.dtype.kind == "f" and values.dtype.kind == "f" and v.size and v.max() <= 1.0 and v.min() >= 0:
        v = v * 255.0
    return np.clip(np.rint(v), 0, 255).astype(np.uint8)


# --- validation ----------------------------------------------------------------------------


def _check_points(points: np.ndarray, path: Path) -> np.ndarray:
    """float32 (N, 3) contiguous, or InputError for empty, non-finite or flat input."""
    if len(points) == 0:
        raise InputError("no points", path)
    with np.errstate(over="ignore"):  # values beyond float32 become inf, reported below
        points = np.asarray(points, dtype=np.float32)
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        bad = int((~finite).sum())
        raise InputError(f"{bad} of {len(points)} points have NaN/inf coordinates", path)
    if np.ptp(points[:, 2]) <= 1e-6 * max(1.0, float(np.abs(points[:, 2]).max())):
        raise InputError("2D-only data: every point has the same z", path)
    return np.ascontiguousarray(points)


def looks_like_millimetres(points: np.ndarray) -> bool:
    """True when float (N, 3) coordinates have millimetre scale (see MM_MIN_* above)."""
    xy_extent = float(np.ptp(points[:, :2], axis=0).max())
    return xy_extent > MM_MIN_XY_EXTENT and float(np.ptp(points[:, 2])) > MM_MIN_HEIGHT_RANGE


def _apply_units(points: np.ndarray, path: Path, *, units: str, allow_mm_conversion: bool) -> np.ndarray:
    if units == "mm":
        return points / np.float32(1000.0)
    if units == "m" or not looks_like_millimetres(points):
        return points
    ext = np.ptp(points, axis=0)
    sizes = f"extent {ext[0]:.0f} x {ext[1]:.0f} x {ext[2]:.0f}"
    if not allow_mm_conversion:
        raise InputError(f"coordinates look like millimetres ({sizes}): pass --units mm", path)
    log.warning("%s: coordinates look like millimetres (%s); converted to metres", path, sizes)
    return points / np.float32(1000.0)


def plane_share(values: np.ndarray, *, bin_m: float = UP_AXIS_BIN_M, min_gap_m: float = 1.5) -> float:
    """Share of ``values`` (float (N,), metres) in the two strongest 3-bin bands >= min_gap apart.

    Along the up axis these bands are a floor and a ceiling; along a horizontal axis they are
    walls, which hold far fewer points in a multi-room scan.
    """
    lo = float(values.min())
    nbins = int(np.ceil((float(values.max()) - lo) / bin_m)) + 1
    counts = np.bincount(((values - lo) / bin_m).astype(np.int64), minlength=nbins).astype(np.float64)
    band = np.convolve(counts, np.ones(3), mode="same")
    first = int(np.argmax(band))
    gap = int(np.ceil(min_gap_m / bin_m))
    far = band.copy()
    far[max(0, first - gap) : first + gap + 1] = 0
    return float((band[first] + far.max()) / len(values))


def _check_up_axis(points: np.ndarray, path: Path) -> None:
    sample = points[:: max(1, len(points) // 200_000)]
    shares = [plane_share(sample[:, a]) for a in range(3)]
    best = int(np.argmax(shares[:2]))
    if shares[2] < UP_AXIS_MIN_RATIO * shares[best]:
        axis = "xy"[best]
        raise InputError(
            f"the scan does not look z-up: floor/ceiling planes lie along {axis} "
            f"({shares[best]:.0%} of points in two {axis}-bands vs {shares[2]:.0%} along z); "
            f"rotate it so that z is up",
            path,
        )


def _write_ply(path: Path, points: np.ndarray, colors: np.ndarray | None) -> None:
    """Binary little-endian PLY (x y z float, red green blue uchar).

    Written by hand because open3d stores coordinates as doubles (twice the size); open3d and
    every PLY reader read this layout.
    """
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    rec = np.empty(len(points), dtype=fields)
    rec["x"], rec["y"], rec["z"] = points[:, 0], points[:, 1], points[:, 2]
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(points)}"]
    header += ["property float x", "property float y", "property float z"]
    if colors is not None:
        rec["red"], rec["green"], rec["blue"] = colors[:, 0], colors[:, 1], colors[:, 2]
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    header.append("end_header")
    with open(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.write(rec.tobytes())
