"""Scenes -> rasters: levels given or estimated, shared grids, the dataset writer, previews, CLI,
and the property the paper relies on (doorways under a lintel: free in O_floor, occupied in
O_ceiling)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from cloud_fixtures import house_points, tilt, two_room_gt_scene
from PIL import Image
from shapely import contains_xy
from typer.testing import CliRunner

from questmaps.cli import app
from questmaps.errors import InputError
from questmaps.io.scene_folder import write_scene
from questmaps.raster.grid import load_raster
from questmaps.raster.scenes import rasterize_dataset, rasterize_scene
from questmaps.scene import Scene
from questmaps.viz.raster_preview import raster_preview, save_raster_preview

KW = {"cell": 0.05, "padding_m": 0.5, "min_count": 1, "ceiling_slice": (0.7, 0.9),
      "floor_slice": (0.1, 0.3), "default_height": 2.6}


def test_uses_given_levels():
    scene = two_room_gt_scene(0)
    shifted = Scene("s", scene.points, levels=[type(scene.levels[0])(0, 0.0, 2.4)])
    (r,) = rasterize_scene(shifted, **KW, image_size=256)
    assert (r.floor_z, r.ceiling_z, r.image_size, r.rotation) == (0.0, 2.4, 256, None)
    assert r.n_points == len(scene.points)


def test_estimates_levels_on_a_shared_grid():
    pts, true = house_points(1, storeys=2, stairs=True)
    rasters = rasterize_scene(Scene("two", pts), **KW)
    assert [r.level for r in rasters] == [0, 1]
    assert rasters[0].grid == rasters[1].grid
    for r, t in zip(rasters, true):
        assert abs(r.floor_z - t.floor_z) < 0.02 and abs(r.ceiling_z - t.ceiling_z) < 0.02
    assert sum(r.n_points for r in rasters) == len(pts)
    # the two storeys have the same plan: their wall cells coincide
    walls = [r.o_ceiling for r in rasters]
    assert (walls[0] & walls[1]).sum() > 0.8 * walls[0].sum()


def test_tilted_scan_is_levelled():
    scene = two_room_gt_scene(2)
    pts, _ = tilt(scene.points, 3.0)
    (r,) = rasterize_scene(Scene("tilted", pts), **KW)
    assert r.rotation is not None
    assert abs(r.floor_z) < 0.03 and abs(r.ceiling_z - 2.6) < 0.03
    (plain,) = rasterize_scene(Scene("flat", scene.points), **KW)
    # levelled, the ceiling slice shows the same walls as the untilted scan (allow 1-cell shifts)
    from scipy.ndimage import binary_dilation

    assert (r.o_ceiling & binary_dilation(plain.o_ceiling, iterations=1)).sum() > 0.8 * plain.o_ceiling.sum()
    (raw,) = rasterize_scene(Scene("tilted", pts), **KW, level_tilt=False)
    assert raw.rotation is None


def test_deterministic():
    scene = two_room_gt_scene(3)
    a, b = rasterize_scene(scene, **KW), rasterize_scene(scene, **KW)
    np.testing.assert_array_equal(a[0].density, b[0].density)
    np.testing.assert_array_equal(a[0].o_floor, b[0].o_floor)
    other = rasterize_scene(two_room_gt_scene(4), **KW)
    assert not np.array_equal(a[0].density, other[0].density)


def test_empty_scene():
    with pytest.raises(InputError, match="no points"):
        rasterize_scene(Scene("empty", np.zeros((0, 3), np.float32)), **KW)


def _dataset(tmp_path, n=2):
    root = tmp_path / "scenes"
    for k in range(n):
        s = two_room_gt_scene(k)
        if k == 1:
            s.levels = []  # estimated
        write_scene(s, root / s.scene_id)
    return root


def test_rasterize_dataset(tmp_path):
    root = _dataset(tmp_path)
    table = rasterize_dataset(root, **KW, image_size=256)
    out = root / "rasters"
    assert list(table.scene_id) == ["box_0", "box_1"]
    assert list(table.levels_source) == ["scene", "estimated"]
    index = pd.read_parquet(out / "rasters.parquet")
    pd.testing.assert_frame_equal(index, table)
    for row in table.itertuples():
        r = load_raster(out / row.raster_path)
        assert r.grid.shape == (row.height, row.width) and r.image_size == 256
        assert Image.open(out / row.preview_path).size[0] > r.grid.width
    params = json.loads((out / "raster_params.json").read_text())
    assert params["cell"] == 0.05 and params["floor_slice"] == [0.1, 0.3]
    # a rerun replaces the outputs; a single scene folder works alone, without previews
    single = rasterize_dataset(root / "box_0", out=tmp_path / "one", preview=False, **KW)
    assert len(single) == 1 and single.preview_path.isna().all()
    assert not (tmp_path / "one" / "box_0" / "preview.png").exists()


def test_rasterize_dataset_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        rasterize_dataset(tmp_path / "nope", **KW)
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no scene folders"):
        rasterize_dataset(tmp_path / "empty", **KW)
    root = _dataset(tmp_path)
    (root / "box_1" / "points.npz").write_bytes(b"garbage")
    with pytest.raises(InputError, match="box_1"):
        rasterize_dataset(root, **KW)


def test_cli_rasterize(tmp_path):
    root = _dataset(tmp_path, n=1)
    runner = CliRunner()
    res = runner.invoke(app, ["rasterize", str(root), "--out", str(tmp_path / "r"), "--no-preview"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "r" / "box_0" / "level_0.npz").is_file()
    assert not (tmp_path / "r" / "box_0" / "preview.png").exists()
    (tmp_path / "empty").mkdir()
    res = runner.invoke(app, ["rasterize", str(tmp_path / "empty")])
    assert res.exit_code == 2 and "no scene folders" in res.output and "Traceback" not in res.output


def test_preview_draws_channels_and_ground_truth(tmp_path):
    scene = two_room_gt_scene(5)
    (r,) = rasterize_scene(scene, **KW)
    bare = np.asarray(raster_preview(r))
    drawn = np.asarray(raster_preview(r, scene))
    assert bare.shape == drawn.shape and bare.shape[1] >= 3 * r.grid.width
    third = bare.shape[1] // 3

    def share(img, cond):
        return cond(img.astype(int)).mean()

    blue = lambda a: (a[..., 2] > 200) & (a[..., 0] < 120)
    green = lambda a: (a[..., 1] > 180) & (a[..., 0] < 120) & (a[..., 2] < 150)
    red = lambda a: (a[..., 0] > 150) & (a[..., 1] < 100) & (a[..., 2] < 100)
    assert share(bare[:, third:2 * third], blue) > 0.005  # ceiling slice in blue
    assert share(bare[:, 2 * third:], green) > 0.005  # floor slice in green
    assert share(bare, red) == 0 and share(drawn, red) > 0  # the doorway overlay
    path = save_raster_preview(tmp_path / "p.png", [r, r], scene)
    assert Image.open(path).size[1] > 2 * bare.shape[0]


def _span(raster, polygon, occupancy) -> float:
    """Share of the positions along a doorway (1-cell steps, 0.1 m in from each jamb) where some
    cell across the wall is occupied. Cells count when their centre lies within half a cell of the
    doorway polygon, so the cells of the lintel's two faces (on the polygon's long sides) count."""
    xs, ys = raster.grid.cell_centers()
    X, Y = np.meshgrid(xs, ys)
    corners = np.asarray(polygon.minimum_rotated_rectangle.exterior.coords)[:4]
    e1, e2 = corners[1] - corners[0], corners[2] - corners[1]
    axis = e1 if np.linalg.norm(e1) >= np.linalg.norm(e2) else e2
    length = float(np.linalg.norm(axis))
    cells = contains_xy(polygon.buffer(raster.grid.cell / 2, join_style="mitre"), X, Y)
    pos = (np.stack([X[cells], Y[cells]], 1) - corners[0]) @ (axis / length)
    keep = (pos > 0.1) & (pos < length - 0.1)
    step = np.floor(pos[keep] / raster.grid.cell).astype(int)
    occ = occupancy[cells][keep]
    return float(np.mean([occ[step == k].any() for k in np.unique(step)]))


def _generated_scenes(min_scenes: int = 3, max_seed: int = 10):
    from questmaps.synth.generate import generate_scene

    scenes = []
    for seed in range(max_seed):
        try:
            scenes.append(generate_scene(seed, difficulty={"points_target": 150_000}, threads=1))
        except RuntimeError:  # the generator gives up on some seeds; that is its own test's matter
            continue
        if len(scenes) == min_scenes:
            break
    assert len(scenes) == min_scenes
    return scenes


def test_doorways_free_in_floor_slice_occupied_in_ceiling_slice():
    """In generated scenes, a doorway under a lintel is crossed by occupied O_ceiling cells and
    free in O_floor; an opening without a lintel is free in both (so O_ceiling sees the lintel)."""
    lintel, open_top = [], []
    for scene in _generated_scenes():
        for r in rasterize_scene(scene, **KW):
            for t in scene.transitions:
                if t.level != r.level or t.kind in ("door_closed", "stairs"):
                    continue
                spans = (_span(r, t.polygon, r.o_floor), _span(r, t.polygon, r.o_ceiling))
                (lintel if t.has_lintel else open_top).append(spans)
    assert len(lintel) >= 8 and len(open_top) >= 2
    floor_span, ceiling_span = np.array(lintel).T
    # furniture beside a doorway (clear of its swing) reaches into the cells of its faces at
    # the floor: up to a sixth of the positions along a door in these three scenes
    assert np.median(floor_span) <= 0.2 and np.median(ceiling_span) >= 0.8
    assert np.mean(ceiling_span > floor_span + 0.3) >= 0.8
    assert np.median(np.array(open_top)[:, 1]) <= 0.2
