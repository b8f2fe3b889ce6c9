"""Scenes and datasets: determinism, difficulty draws, splits, held-out styles, resume, CLI."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import yaml
from shapely import contains_xy
from synth_fixtures import two_room_house
from typer.testing import CliRunner

from questmaps.cli import app
from questmaps.errors import InputError
from questmaps.io.scene_folder import read_scene
from questmaps.synth import generate
from questmaps.synth.generate import (
    draw_difficulty,
    generate_dataset,
    generate_scene,
    heldout_flags,
    heldout_style_request,
    resolve_difficulty,
    split_of_scenes,
)
from questmaps.synth.stations import place_scanners

SMALL = {"points_target": 15_000}


@pytest.fixture
def fake_builder(monkeypatch):
    """Replace build_house by the two-room fixture; records the keyword arguments of each call."""
    calls: list[dict] = []

    def build(**kwargs):
        calls.append(kwargs)
        house = two_room_house()
        house.meta = {
            "seed": kwargs["seed"],
            "style": {"wall_style": "manhattan"} | (kwargs["style"] or {}),
        }
        return house

    monkeypatch.setattr(generate, "_build_house", build)
    return calls


def test_scene_is_deterministic_per_seed(fake_builder):
    a = generate_scene(5, difficulty=SMALL, threads=1)
    b = generate_scene(5, difficulty=SMALL, threads=1)
    c = generate_scene(6, difficulty=SMALL, threads=1)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.colors, b.colors)
    assert a.meta == b.meta
    assert a.points.shape != c.points.shape or not np.array_equal(a.points, c.points)
    assert a.scene_id == "synth_000005"
    assert a.meta["seed"] == 5 and a.meta["style"]["wall_style"] == "manhattan"
    assert len(a.rooms) == 2 and len(a.transitions) == 1 and len(a.objects) == 1 and a.levels


def test_difficulty_draws_stay_in_their_ranges():
    knobs = {"noise_sigma": [0.01, 0.02], "scanners_per_room": [2, 3], "ceiling_hole_share": 1.0}
    draws = [draw_difficulty(knobs, rng=np.random.default_rng(s)) for s in range(30)]
    noise = [d["noise_sigma"] for d in draws]
    assert min(noise) >= 0.01 and max(noise) <= 0.02 and np.std(noise) > 0
    assert all(d["scanners_per_room"] == [2, 3] for d in draws)
    assert all(1 <= d["ceiling_holes"] <= 4 for d in draws)
    never = draw_difficulty(
        {"ceiling_hole_share": 0.0, "unscanned_room_share": 0.0}, rng=np.random.default_rng(0)
    )
    assert never["ceiling_holes"] == 0 and never["unscanned_room"] is False
    ints = {
        draw_difficulty({"points_target": [1000, 1003]}, rng=np.random.default_rng(s))[
            "points_target"
        ]
        for s in range(40)
    }
    assert ints <= {1000, 1001, 1002, 1003} and len(ints) > 1


@pytest.mark.parametrize(
    "knobs",
    [
        {"noise": 0.1},
        {"noise_sigma": "high"},
        {"noise_sigma": [0.02, 0.01]},
        {"ceiling_hole_share": 2.0},
    ],
)
def test_bad_difficulty_raises(knobs):
    with pytest.raises(InputError):
        resolve_difficulty(knobs)


def test_unscanned_room_and_holes_show_in_the_scan(fake_builder):
    house = two_room_house()
    full = generate_scene(1, difficulty=SMALL | {"unscanned_room_share": 0.0}, threads=1)
    part = generate_scene(1, difficulty=SMALL | {"unscanned_room_share": 1.0}, threads=1)
    (gone,) = part.meta["unscanned_rooms"]
    poly = house.rooms[gone].polygon
    n_full = contains_xy(poly, full.points[:, 0], full.points[:, 1]).sum()
    n_part = contains_xy(poly, part.points[:, 0], part.points[:, 1]).sum()
    assert n_part < 0.5 * n_full
    holed = generate_scene(1, difficulty=SMALL | {"ceiling_hole_share": 1.0}, threads=1)
    assert 1 <= len(holed.meta["ceiling_hole_discs"]) <= 4


def test_no_room_is_left_unscanned_behind_a_closed_door(monkeypatch):
    monkeypatch.setattr(
        generate, "_build_house", lambda **kw: two_room_house(door_kind="door_closed")
    )
    scene = generate_scene(2, difficulty=SMALL | {"unscanned_room_share": 1.0}, threads=1)
    assert scene.meta["unscanned_rooms"] == []
    assert scene.meta["difficulty"]["unscanned_room"] is False  # the outcome, not the draw


def test_place_scanners_counts_and_free_space():
    house = two_room_house()
    out = place_scanners(house, rng=np.random.default_rng(0), per_room=(3, 3))
    assert np.bincount(out.scanner_rooms).tolist() == [3, 3]
    np.testing.assert_array_equal(
        out.scanner_positions[0], house.scanner_positions[0]
    )  # kept first
    for pos, room in zip(out.scanner_positions, out.scanner_rooms):
        assert contains_xy(house.rooms[room].polygon.buffer(-0.3), float(pos[0]), float(pos[1]))
        assert 1.2 <= pos[2] <= 1.7
    table = house.objects[0]
    near_table = np.all(
        np.abs(out.scanner_positions[:, :2] - table.center[:2]) < table.half_extents[:2] + 0.2,
        axis=1,
    )
    assert not near_table.any()
    one = place_scanners(house, rng=np.random.default_rng(0), per_room=(1, 1))
    assert len(one.scanner_positions) == 2
    with pytest.raises(InputError):
        place_scanners(house, rng=np.random.default_rng(0), per_room=(2, 1))


def test_splits_by_seed_range():
    names = split_of_scenes(10, {"train": 0.7, "val": 0.1, "test": 0.2})
    assert names == ["train"] * 7 + ["val"] + ["test"] * 2
    assert split_of_scenes(1, {"train": 0.7, "val": 0.1, "test": 0.2}) == ["train"]
    for bad in ({"train": 0.7, "test": 0.2}, {"train": 1.2, "test": -0.2}, {}):
        with pytest.raises(InputError):
            split_of_scenes(10, bad)
    assert heldout_flags(4, 0.5) == [False, True, False, True]
    assert heldout_flags(3, 0.0) == [False] * 3 and all(heldout_flags(3, 1.0))


def test_heldout_style_requests():
    assert heldout_style_request("curved_walls", rng=np.random.default_rng(0)) == {
        "wall_style": "curved"
    }
    assert heldout_style_request("U_footprint", rng=np.random.default_rng(0)) == {"footprint": "U"}
    rot = heldout_style_request("rotated", rng=np.random.default_rng(0))["rotation_deg"]
    assert rot % 90 > 1
    with pytest.raises(InputError):
        heldout_style_request("wobbly_walls", rng=np.random.default_rng(0))


def test_dataset_table_splits_heldout_and_round_trip(tmp_path, fake_builder):
    df = generate_dataset(
        tmp_path, n_scenes=10, seed=100, difficulty=SMALL, threads=1, progress=False
    )
    assert df["seed"].tolist() == list(range(100, 110))
    assert df["split"].tolist() == ["train"] * 7 + ["val"] + ["test"] * 2
    assert df.loc[df.heldout_style, "split"].unique().tolist() == ["test"]
    assert df.loc[df.split == "test", "heldout_style"].tolist() == [False, True]
    assert df.loc[df.heldout_style, "style_wall_style"].tolist() == ["curved"]
    assert (df.loc[~df.heldout_style, "style_wall_style"] == "manhattan").all()
    # the builder was told to avoid the held-out style everywhere, and asked for it once
    assert all(c["heldout_styles"] == ("curved_walls",) for c in fake_builder)
    assert [c["style"] for c in fake_builder].count({"wall_style": "curved"}) == 1

    table = pd.read_parquet(tmp_path / "scenes.parquet")
    pd.testing.assert_frame_equal(table, df)
    for col in (
        "n_rooms",
        "n_levels",
        "n_transitions",
        "n_objects",
        "n_points",
        "diff_noise_sigma",
    ):
        assert col in table
    row = table.iloc[3]
    scene = read_scene(tmp_path / row.scene_id)
    assert len(scene.points) == row.n_points and len(scene.rooms) == row.n_rooms
    assert len(scene.transitions) == row.n_transitions and len(scene.objects) == row.n_objects
    assert scene.meta["difficulty"]["noise_sigma"] == row.diff_noise_sigma
    params = json.loads((tmp_path / "synth_params.json").read_text())
    assert params["seed"] == 100 and params["difficulty"]["points_target"] == 15_000


def test_rerun_resumes_and_changed_settings_regenerate(tmp_path, fake_builder):
    generate_dataset(tmp_path, n_scenes=3, seed=0, difficulty=SMALL, threads=1, progress=False)
    assert len(fake_builder) == 3
    stamp = (tmp_path / "synth_000001" / "points.npz").stat().st_mtime_ns
    again = generate_dataset(
        tmp_path, n_scenes=3, seed=0, difficulty=SMALL, threads=1, progress=False
    )
    assert len(fake_builder) == 3  # nothing rebuilt
    assert (tmp_path / "synth_000001" / "points.npz").stat().st_mtime_ns == stamp
    assert again["n_points"].min() > 0
    generate_dataset(
        tmp_path,
        n_scenes=3,
        seed=0,
        difficulty={"points_target": 12_000},
        threads=1,
        progress=False,
    )
    assert len(fake_builder) == 6


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_scenes": 0},
        {"n_scenes": 2, "splits": {"train": 0.5, "test": 0.2}},
        {"n_scenes": 2, "difficulty": {"sparkle": 1}},
        {"n_scenes": 2, "heldout_styles": ["wobbly_walls"]},
        {"n_scenes": 2, "seed": -1},
        {"n_scenes": 2, "heldout_share": 1.5},
    ],
)
def test_bad_dataset_arguments_raise(tmp_path, fake_builder, kwargs):
    with pytest.raises(InputError):
        generate_dataset(tmp_path, progress=False, **kwargs)
    assert fake_builder == []


def test_cli_synth(tmp_path, fake_builder):
    params = {
        "synth": {"out": "ignored", "scenes": 99, "seed": 7, "difficulty": SMALL, "threads": 1}
    }
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    out = tmp_path / "scenes"
    res = CliRunner().invoke(
        app,
        [
            "synth",
            "--out",
            str(out),
            "--scenes",
            "2",
            "--seed",
            "3",
            "--params",
            str(tmp_path / "params.yaml"),
        ],
    )
    assert res.exit_code == 0, res.output
    assert pd.read_parquet(out / "scenes.parquet")["seed"].tolist() == [3, 4]
    bad = {"synth": {"difficulty": {"sparkle": 1}}}
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(bad))
    res = CliRunner().invoke(
        app, ["synth", "--out", str(out), "--params", str(tmp_path / "bad.yaml")]
    )
    assert res.exit_code == 2 and "sparkle" in res.output


def test_real_builder_scene():
    pytest.importorskip("questmaps.synth.build")
    scene = generate_scene(11, max_rooms=4, difficulty={"points_target": 40_000}, threads=1)
    assert 3 <= len(scene.rooms) <= 8 and scene.transitions and scene.levels
    assert len(scene.points) > 20_000
    # most points lie inside the house's rooms or walls, not in the void around it
    lo = np.min([r.polygon.bounds[:2] for r in scene.rooms], axis=0) - 1.0
    hi = np.max([r.polygon.bounds[2:] for r in scene.rooms], axis=0) + 1.0
    inside = np.all((scene.points[:, :2] > lo) & (scene.points[:, :2] < hi), axis=1)
    assert inside.mean() > 0.97
    curved = generate_scene(
        12,
        max_rooms=4,
        style=heldout_style_request("curved_walls", rng=np.random.default_rng(0)),
        heldout_styles=("curved_walls",),
        difficulty={"points_target": 20_000},
        threads=1,
    )
    assert curved.meta["style"]["wall_style"] == "curved"
