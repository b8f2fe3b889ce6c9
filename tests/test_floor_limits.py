"""Scans at the edges of what the map handles: a 200 m x 200 m extent (refused before anything
large is allocated), a single room, a level without walls, empty and malformed clouds, and the
level estimation's bounded subsample. Mapped in-process with the training-free segmenter so the
tests take seconds."""

from __future__ import annotations

import numpy as np
import pytest
from cloud_fixtures import _rect, add_noise, house_points

from questmaps.errors import InputError
from questmaps.levels import level_scan
from questmaps.pipeline.map_scene import map_scene
from questmaps.raster.grid import GridSpec
from questmaps.raster.scenes import MAX_LEVEL_CELLS, check_grid_size


def _map(tmp_path, points: np.ndarray, name: str = "scan"):
    path = tmp_path / f"{name}.npy"
    np.save(path, np.asarray(points, np.float32))
    out = tmp_path / f"{name}-bundle"
    return map_scene(path, out=out, segmenter="geometric", pictures=False, progress=False), out


def _one_room(seed: int = 0, size=(5.0, 4.0), height=2.6, density=400.0, walls=True, ceiling=True):
    rng = np.random.default_rng(seed)
    w, d = size
    parts = [_rect(rng, int(w * d * density), 0, w, 0, d, 0.0, 0.0, 2)]
    if ceiling:
        parts.append(_rect(rng, int(w * d * density), 0, w, 0, d, height, height, 2))
    if walls:
        for y in (0.0, d):
            parts.append(_rect(rng, int(w * height * density), 0, w, y, y, 0.0, height, 1))
        for x in (0.0, w):
            parts.append(_rect(rng, int(d * height * density), x, x, 0, d, 0.0, height, 0))
    return add_noise(rng, np.concatenate(parts), 0.004)


def test_200m_floor_is_refused_with_one_line(tmp_path):
    pts, _ = house_points(0)
    far = np.array([[-100, -100, 1.0], [100, 100, 1.0], [-100, 100, 1.0], [100, -100, 1.0]], np.float32)
    with pytest.raises(InputError) as err:
        _map(tmp_path, np.concatenate([pts, far]), "huge")
    msg = str(err.value)
    assert "\n" not in msg and "huge.npy" in msg
    assert "201 m x 201 m" in msg and "larger raster cell" in msg
    assert not (tmp_path / "huge-bundle").exists()


def test_grid_size_limit_edges():
    side = int(MAX_LEVEL_CELLS**0.5)
    check_grid_size(GridSpec(0.0, 0.0, 0.05, side, side))  # at the limit: fine
    with pytest.raises(InputError, match="at most 4.0 M cells"):
        check_grid_size(GridSpec(0.0, 0.0, 0.05, side + 1, side + 1))
    check_grid_size(GridSpec(0.0, 0.0, 0.05, 4000, 4000), max_cells=16_000_000)


def test_single_room_scan_maps_to_one_room(tmp_path):
    summary, out = _map(tmp_path, _one_room(), "room")
    assert summary.levels == 1 and summary.rooms == 1 and summary.transitions == 0
    assert (out / "bundle.json").is_file()


def test_level_without_walls_maps_one_storey(tmp_path):
    """Floor and ceiling planes only: no wall rises from either; the upper slab is taken as the
    ceiling (one storey, not two), and the map holds at most the one room the slabs cover."""
    summary, _ = _map(tmp_path, _one_room(walls=False), "slabs")
    assert summary.levels == 1 and summary.rooms <= 1


def test_floor_only_scan(tmp_path):
    """A bare floor (no walls, no ceiling) is not a crash."""
    rng = np.random.default_rng(1)
    floor = add_noise(rng, _rect(rng, 20_000, 0, 8, 0, 6, 0.0, 0.0, 2), 0.003)
    try:
        summary, _ = _map(tmp_path, floor, "floor")
    except InputError as exc:
        assert "\n" not in str(exc)
    else:
        assert summary.levels == 1


@pytest.mark.parametrize(
    "points, match",
    [
        (np.zeros((0, 3), np.float32), "no points|empty"),
        (np.full((100, 3), np.nan, np.float32), "NaN|inf|finite"),
        (np.zeros((50, 2), np.float32), "3|columns|shape"),
    ],
    ids=["empty", "nan", "2d"],
)
def test_malformed_clouds_are_refused(tmp_path, points, match):
    with pytest.raises(InputError, match=match):
        _map(tmp_path, points, "bad")


def test_level_scan_subsample_gives_the_same_levels():
    """Clouds beyond ``max_points`` are estimated on a stride subsample (bounded memory)."""
    pts, true = house_points(3, storeys=2)
    _, _, full = level_scan(pts)
    _, _, sub = level_scan(pts, max_points=len(pts) // 3)
    assert len(full) == len(sub) == 2
    for a, b, t in zip(full, sub, true):
        assert abs(a.floor_z - b.floor_z) < 0.02 and abs(a.floor_z - t.floor_z) < 0.02
        assert abs(a.ceiling_z - b.ceiling_z) < 0.02
