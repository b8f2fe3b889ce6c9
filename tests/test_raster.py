"""{D, O_ceiling, O_floor}: binning against a reference, slices, grid metadata and round-trips."""

from __future__ import annotations

import json

import numpy as np
import pytest

import questmaps.raster.grid as raster_mod
from questmaps.errors import InputError
from questmaps.raster.grid import GridSpec, Raster, fit_grid, load_raster, rasterize, save_raster


def _points_off_boundaries(rng, grid: GridSpec, n: int, z_range=(0.0, 3.0)) -> np.ndarray:
    """Points in random cells, 5-95% into the cell, so float32 and float64 binning agree."""
    col = rng.integers(0, grid.width, n)
    row = rng.integers(0, grid.height, n)
    x = grid.origin_x + (col + rng.uniform(0.05, 0.95, n)) * grid.cell
    y = grid.origin_y + (row + rng.uniform(0.05, 0.95, n)) * grid.cell
    z = rng.uniform(*z_range, n)
    return np.stack([x, y, z], 1).astype(np.float32)


def _reference(points, grid, floor_z, h, cs, fs, min_count):
    p = points.astype(np.float64)
    col = np.floor((p[:, 0] - grid.origin_x) / grid.cell).astype(int)
    row = np.floor((p[:, 1] - grid.origin_y) / grid.cell).astype(int)
    ok = (col >= 0) & (col < grid.width) & (row >= 0) & (row < grid.height)
    col, row, rel = col[ok], row[ok], (p[ok, 2] - floor_z) / h
    counts = np.zeros(grid.shape)
    np.add.at(counts, (row, col), 1)

    def occ(lo, hi):
        c = np.zeros(grid.shape)
        sel = (rel >= lo) & (rel <= hi)
        np.add.at(c, (row[sel], col[sel]), 1)
        return c >= min_count

    return counts / counts.max(), occ(*cs), occ(*fs)


@pytest.mark.parametrize("seed", range(4))
def test_matches_reference(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    # small chunks/blocks so the test crosses chunk and block boundaries (and a partial chunk)
    monkeypatch.setattr(raster_mod, "_CHUNK", 1000)
    monkeypatch.setattr(raster_mod, "_BLOCK", 7000)
    cell = float(rng.choice([0.02, 0.05, 0.1]))
    grid = GridSpec(float(rng.uniform(-50, 50)), float(rng.uniform(-50, 50)), cell,
                    int(rng.integers(20, 90)), int(rng.integers(20, 90)))
    floor_z, h = float(rng.uniform(-3, 3)), float(rng.uniform(2.2, 3.5))
    pts = _points_off_boundaries(rng, grid, 20_345, z_range=(floor_z - 0.2, floor_z + h + 0.2))
    cs, fs = (0.7, 0.9), (0.1, 0.3)
    min_count = int(rng.integers(1, 4))
    r = rasterize(pts, floor_z=floor_z, ceiling_z=floor_z + h, grid=grid, min_count=min_count)
    d, oc, of = _reference(pts, grid, floor_z, h, cs, fs, min_count)
    np.testing.assert_allclose(r.density, d, rtol=1e-6)
    np.testing.assert_array_equal(r.o_ceiling, oc)
    np.testing.assert_array_equal(r.o_floor, of)
    assert r.density.dtype == np.float32 and r.o_floor.dtype == bool
    assert r.density.max() == 1.0 and r.n_points == len(pts)


def test_overlapping_slices_count_in_both():
    grid = GridSpec(0.0, 0.0, 1.0, 2, 1)
    pts = np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.1]], np.float32)
    r = rasterize(pts, floor_z=0.0, ceiling_z=1.0, grid=grid, ceiling_slice=(0.4, 0.6),
                  floor_slice=(0.3, 0.7))
    assert r.o_ceiling.tolist() == [[True, False]] and r.o_floor.tolist() == [[True, False]]


def test_slice_bounds_are_inclusive_and_min_count():
    grid = GridSpec(0.0, 0.0, 1.0, 4, 1)
    z = [0.7, 0.9, 0.1, 0.3]  # h = 1: each exactly on a slice bound
    pts = np.array([[i + 0.5, 0.5, zi] for i, zi in enumerate(z)], np.float32)
    r = rasterize(pts, floor_z=0.0, ceiling_z=1.0, grid=grid)
    assert r.o_ceiling.tolist() == [[True, True, False, False]]
    assert r.o_floor.tolist() == [[False, False, True, True]]
    r2 = rasterize(np.concatenate([pts, pts[:1]]), floor_z=0.0, ceiling_z=1.0, grid=grid, min_count=2)
    assert r2.o_ceiling.tolist() == [[True, False, False, False]]
    assert not r2.o_floor.any()
    # density: count / max count
    np.testing.assert_allclose(r2.density, [[1.0, 0.5, 0.5, 0.5]])


def test_points_outside_or_not_finite_are_ignored():
    grid = GridSpec(0.0, 0.0, 0.5, 4, 4)
    pts = np.array(
        [[0.1, 0.1, 1.0], [-0.1, 0.1, 1.0], [0.1, -0.01, 1.0], [2.0, 1.0, 1.0], [1.0, 2.0, 1.0],
         [np.nan, 1.0, 1.0], [1.0, np.inf, 1.0], [1.9, 1.9, 1.0]], np.float32
    )
    r = rasterize(pts, floor_z=0.0, ceiling_z=2.6, grid=grid)
    assert r.n_points == 2
    occupied = np.argwhere(r.density > 0).tolist()
    assert occupied == [[0, 0], [3, 3]]


def test_no_ceiling_uses_default_height():
    pts = np.array([[0.0, 0.0, 2.0], [1.0, 1.0, 0.5]], np.float32)
    r = rasterize(pts, floor_z=0.0, ceiling_z=None, default_height=2.5, cell=0.5, padding_m=0.5)
    assert r.height_assumed and r.ceiling_z == 2.5
    assert r.o_ceiling.sum() == 1 and r.o_floor.sum() == 1  # 2.0 in [1.75, 2.25], 0.5 in [0.25, 0.75]


def test_bad_input():
    pts = np.zeros((5, 3), np.float32)
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        rasterize(pts[:, :2], floor_z=0, ceiling_z=2.6)
    with pytest.raises(InputError, match="not above"):
        rasterize(pts, floor_z=3.0, ceiling_z=2.6)
    with pytest.raises(InputError, match="min_count"):
        rasterize(pts, floor_z=0, ceiling_z=2.6, min_count=0)
    with pytest.raises(InputError, match="floor_slice"):
        rasterize(pts, floor_z=0, ceiling_z=2.6, floor_slice=(0.3, 0.1))
    with pytest.raises(InputError, match="no points"):
        rasterize(np.zeros((0, 3), np.float32), floor_z=0, ceiling_z=2.6)
    with pytest.raises(InputError, match="NaN"):
        rasterize(np.array([[np.nan, 0, 0]], np.float32), floor_z=0, ceiling_z=2.6)
    with pytest.raises(InputError, match="cell"):
        fit_grid(pts[:, :2], cell=0.0, padding_m=0.5)


def test_fit_grid_keeps_aspect_ratio_and_covers_points():
    rng = np.random.default_rng(1)
    xy = np.stack([rng.uniform(3, 13, 1000), rng.uniform(-1, 1, 1000)], 1)
    xy[0], xy[1] = (3.0, -1.0), (13.0, 1.0)
    g = fit_grid(xy, cell=0.05, padding_m=0.5)
    # square cells: 11 m x 3 m padded box -> ~220 x 60 cells
    assert abs(g.width * g.cell - 11.0) <= 0.1 and abs(g.height * g.cell - 3.0) <= 0.1
    assert g.origin_x % 0.05 == pytest.approx(0, abs=1e-9) or g.origin_x % 0.05 == pytest.approx(0.05)
    cr = g.world_to_pixel(xy)
    assert (cr >= 0).all() and (cr[:, 0] < g.width).all() and (cr[:, 1] < g.height).all()
    # no padding: the extreme points still fall on the grid
    g0 = fit_grid(np.array([[0.0, 0.0], [1.0, 2.0]]), cell=0.5, padding_m=0.0)
    r = rasterize(np.array([[0, 0, 1], [1, 2, 1]], np.float32), floor_z=0, ceiling_z=2.6, grid=g0)
    assert r.n_points == 2


def test_world_pixel_round_trip():
    rng = np.random.default_rng(2)
    g = GridSpec(-12.35, 40.1, 0.05, 300, 200)
    xy = rng.uniform([-12, 41], [2, 49], size=(500, 2))
    np.testing.assert_allclose(g.pixel_to_world(g.world_to_pixel(xy)), xy, atol=1e-9)
    xs, ys = g.cell_centers()
    centres = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    cr = g.world_to_pixel(centres)
    np.testing.assert_allclose(cr - np.floor(cr), 0.5, atol=1e-6)
    # a rasterised point lands in the cell that world_to_pixel names
    pts = np.hstack([xy, np.full((len(xy), 1), 1.0)]).astype(np.float32)
    for p, (c, r_) in zip(pts[:50], np.floor(g.world_to_pixel(pts[:50, :2])).astype(int)):
        one = rasterize(p[None], floor_z=0.0, ceiling_z=2.6, grid=g)
        assert one.density[r_, c] == 1.0 and one.density.sum() == 1.0


def _raster(rotation=None) -> Raster:
    rng = np.random.default_rng(3)
    pts = rng.uniform([0, 0, 0], [4, 3, 2.6], (5000, 3)).astype(np.float32)
    return rasterize(pts, floor_z=0.0, ceiling_z=2.6, level=1, image_size=256, rotation=rotation)


def test_save_load_round_trip(tmp_path):
    rot = np.array([[1, 0, 0], [0, np.cos(0.03), -np.sin(0.03)], [0, np.sin(0.03), np.cos(0.03)]])
    r = _raster(rot)
    path = save_raster(r, tmp_path / "lv")
    assert path.suffix == ".npz" and path.with_suffix(".json").is_file()
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["grid"]["cell"] == r.grid.cell and meta["grid"]["origin_x"] == r.grid.origin_x
    assert meta["channels"] == ["D", "O_ceiling", "O_floor"] and meta["image_size"] == 256
    back = load_raster(path)
    assert back.grid == r.grid and back.level == 1 and back.n_points == 5000
    assert (back.floor_z, back.ceiling_z, back.image_size) == (0.0, 2.6, 256)
    np.testing.assert_array_equal(back.density, r.density)
    np.testing.assert_array_equal(back.o_ceiling, r.o_ceiling)
    np.testing.assert_array_equal(back.o_floor, r.o_floor)
    np.testing.assert_allclose(back.rotation, rot)
    np.testing.assert_allclose(back.levelled_xy([[1.0, 2.0]]), (np.array([1.0, 2.0, 0.0]) @ rot.T)[None, :2])
    # world <-> pixel survives the save
    xy = np.array([[0.3, 0.7], [3.9, 2.95]])
    np.testing.assert_allclose(back.grid.pixel_to_world(back.grid.world_to_pixel(xy)), xy)
    assert not list(tmp_path.glob(".*"))


def test_channels():
    r = _raster()
    multi = r.channels()
    assert multi.shape == (3, *r.grid.shape) and multi.dtype == np.float32
    np.testing.assert_array_equal(multi[1], r.o_ceiling)
    assert r.channels("single").shape == (1, *r.grid.shape)
    with pytest.raises(ValueError):
        r.channels("rgb")


def test_load_errors(tmp_path):
    path = save_raster(_raster(), tmp_path / "lv.npz")
    meta_path = path.with_suffix(".json")
    good_meta = meta_path.read_text()
    with pytest.raises(InputError, match="missing"):
        load_raster(tmp_path / "other.npz")
    meta_path.write_text("{not json")
    with pytest.raises(InputError, match="invalid JSON"):
        load_raster(path)
    meta_path.write_text(json.dumps({**json.loads(good_meta), "schema_version": "2.0"}))
    with pytest.raises(InputError, match="schema"):
        load_raster(path)
    meta_path.write_text(json.dumps({k: v for k, v in json.loads(good_meta).items() if k != "grid"}))
    with pytest.raises(InputError, match="incomplete"):
        load_raster(path)
    bad_grid = json.loads(good_meta)
    bad_grid["grid"]["width"] += 1
    meta_path.write_text(json.dumps(bad_grid))
    with pytest.raises(InputError, match="shape"):
        load_raster(path)
    meta_path.write_text(good_meta)
    path.write_bytes(b"garbage")
    with pytest.raises(InputError, match="unreadable"):
        load_raster(path)


def test_empty_level_on_a_shared_grid():
    grid = GridSpec(0.0, 0.0, 0.5, 6, 4)
    r = rasterize(np.zeros((0, 3), np.float32), floor_z=0.0, ceiling_z=2.6, grid=grid)
    assert r.n_points == 0 and r.density.shape == (4, 6) and not r.density.any()
    assert not r.o_ceiling.any() and not r.o_floor.any()
