"""Scan simulation on the two-room fixture: geometry, scan effects, colours, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from shapely import contains_xy
from synth_fixtures import HEIGHT, SCANNERS, two_room_house, two_room_scene

from questmaps.errors import InputError
from questmaps.o3d import o3d
from questmaps.synth.colors import RoomLookup, surface_palette
from questmaps.synth.house import SURFACE_CLASSES, House
from questmaps.synth.scan import panorama_grid, scan_house, scan_house_detailed
from questmaps.synth.scan_effects import draw_ceiling_holes

CLEAN = {"noise_sigma": 0.0, "outlier_share": 0.0, "mixed_pixel_share": 0.0}


def _scan(house: House | None = None, seed: int = 0, n: int = 60_000, **kw):
    return scan_house_detailed(
        house or two_room_house(), rng=np.random.default_rng(seed), points_target=n, threads=1, **kw
    )


def _distance_to_mesh(house: House, pts: np.ndarray) -> np.ndarray:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(house.vertices), o3d.core.Tensor(house.triangles.astype(np.uint32))
    )
    return scene.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()


def _in_room(pts: np.ndarray, house: House, room_id: int) -> np.ndarray:
    return contains_xy(house.rooms[room_id].polygon, pts[:, 0], pts[:, 1])


def test_same_seed_same_scan_and_other_seed_differs():
    a, b, c = _scan(seed=3), _scan(seed=3), _scan(seed=4)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.colors, b.colors)
    assert a.points.shape != c.points.shape or not np.array_equal(a.points, c.points)


def test_types_and_point_count_near_target():
    pts, cols = scan_house(two_room_house(), rng=np.random.default_rng(0), points_target=50_000)
    assert pts.dtype == np.float32 and pts.shape[1] == 3
    assert cols.dtype == np.uint8 and cols.shape == pts.shape
    # A closed house returns nearly every ray; only the tripod cone and the grid rounding differ.
    assert 0.85 * 50_000 < len(pts) <= 1.05 * 50_000


def test_hits_lie_on_surfaces_except_outliers():
    house = two_room_house()
    res = _scan(house, noise_sigma=0.002, outlier_share=0.01, mixed_pixel_share=0.3)
    dist = _distance_to_mesh(house, res.points)
    on = ~res.is_outlier
    assert np.mean(dist[on] < 0.02) > 0.995
    far = dist > 0.05
    assert far.sum() > 0.3 * res.is_outlier.sum()  # outliers really are off the surfaces
    assert np.mean(far & on) < 0.002  # and almost nothing else is


def test_outlier_share_is_honoured():
    res = _scan(outlier_share=0.05, mixed_pixel_share=0.0)
    assert 0.04 < res.is_outlier.mean() < 0.06
    none = _scan(**CLEAN)
    assert not none.is_outlier.any()


def test_mixed_pixels_sit_between_surfaces_at_depth_edges():
    house = two_room_house()
    res = _scan(house, noise_sigma=0.0, outlier_share=0.0, mixed_pixel_share=1.0)
    assert 0 < res.is_outlier.mean() < 0.05  # only depth-edge pixels
    dist = _distance_to_mesh(house, res.points[res.is_outlier])
    assert np.median(dist) > 0.03


def test_density_falls_with_distance_and_tripod_cone_is_empty():
    house = two_room_house()
    res = _scan(house, n=120_000, unscanned_rooms=(1,), **CLEAN)
    floor = res.points[np.abs(res.points[:, 2]) < 0.01]
    r = np.linalg.norm(floor[:, :2] - np.array(SCANNERS[0][:2]), axis=1)
    near = np.sum((r > 1.2) & (r < 1.5)) / (np.pi * (1.5**2 - 1.2**2))
    far = np.sum((r > 2.2) & (r < 2.5)) / (np.pi * (2.5**2 - 2.2**2))
    assert near > 1.8 * far  # ~ 1 / distance^2 on the floor, more with obliquity
    cone_radius = SCANNERS[0][2] * np.tan(np.deg2rad(35.0))
    assert np.sum(r < 0.9 * cone_radius) == 0


def test_furniture_casts_a_shadow():
    house = two_room_house()
    res = _scan(house, n=120_000, unscanned_rooms=(1,), **CLEAN)
    floor = res.points[np.abs(res.points[:, 2]) < 0.01]
    behind_table = np.linalg.norm(floor[:, :2] - [0.5, 3.0], axis=1) < 0.2
    open_floor = np.linalg.norm(floor[:, :2] - [0.45, 0.55], axis=1) < 0.2  # about as far away
    assert open_floor.sum() > 20
    assert behind_table.sum() < 0.1 * open_floor.sum()


def test_unscanned_room_only_gets_what_the_door_shows():
    house = two_room_house()
    full = _scan(house, **CLEAN)
    part = _scan(house, unscanned_rooms=(1,), **CLEAN)
    n_full, n_part = _in_room(full.points, house, 1).sum(), _in_room(part.points, house, 1).sum()
    assert 0 < n_part < 0.3 * n_full
    assert set(np.unique(part.scanner)) == {0}
    closed = _scan(two_room_house(door_kind="door_closed"), unscanned_rooms=(1,), **CLEAN)
    assert _in_room(closed.points, house, 1).sum() == 0  # a closed door hides the room


def test_ceiling_hole_removes_ceiling_points_locally():
    house = two_room_house()
    disc = np.array([[5.6, 2.5, HEIGHT, 0.5]])
    base = _scan(house, **CLEAN)
    holed = _scan(house, ceiling_hole_discs=disc, **CLEAN)

    def ceiling(p):
        return p[p[:, 2] > HEIGHT - 0.01]

    def inside(p, r):
        return np.linalg.norm(p[:, :2] - disc[0, :2], axis=1) < r

    cb, ch = ceiling(base.points), ceiling(holed.points)
    assert inside(cb, 0.5).sum() > 50
    assert inside(ch, 0.5).sum() == 0
    ratio = (~inside(ch, 0.6)).sum() / (~inside(cb, 0.6)).sum()
    assert 0.95 < ratio < 1.05


def test_random_ceiling_holes_lie_on_the_ceiling():
    house = two_room_house()
    discs = draw_ceiling_holes(
        house, rng=np.random.default_rng(0), count=5, radius_range=(0.3, 0.4)
    )
    assert discs.shape == (5, 4)
    np.testing.assert_allclose(discs[:, 2], HEIGHT)
    assert np.all((discs[:, 3] >= 0.3) & (discs[:, 3] <= 0.4))
    in_a_room = _in_room(discs, house, 0) | _in_room(discs, house, 1)
    assert in_a_room.sum() >= 4  # the doorway strip ceiling is the only other ceiling
    assert draw_ceiling_holes(house, rng=np.random.default_rng(0), count=0).shape == (0, 4)
    res = _scan(house, ceiling_holes=3, **CLEAN)
    assert len(res.points) < len(_scan(house, **CLEAN).points)


def test_windows_let_most_rays_through():
    house = two_room_house()
    # A glass pane across room 0 at x = 3.5 (floor to ceiling).
    v0 = len(house.vertices)
    pane_v = np.array(
        [[3.5, 0, 0], [3.5, 3.3, 0], [3.5, 0, HEIGHT], [3.5, 3.3, HEIGHT]], np.float32
    )
    glass = dataclasses.replace(
        house,
        vertices=np.concatenate([house.vertices, pane_v]),
        triangles=np.concatenate([house.triangles, np.array([[0, 1, 2], [1, 3, 2]]) + v0]).astype(
            np.int32
        ),
        triangle_class=np.concatenate(
            [house.triangle_class, [SURFACE_CLASSES["window"]] * 2]
        ).astype(np.uint8),
        triangle_room=np.concatenate([house.triangle_room, [0, 0]]).astype(np.int32),
    )
    is_pane = np.isin(
        np.arange(len(glass.triangles)), [len(house.triangles), len(house.triangles) + 1]
    )
    opaque = _scan(glass, window_return_share=1.0, unscanned_rooms=(1,), **CLEAN)
    clear = _scan(glass, window_return_share=0.2, unscanned_rooms=(1,), **CLEAN)
    share = is_pane[clear.triangle].sum() / is_pane[opaque.triangle].sum()
    assert 0.15 < share < 0.25
    # The rays that pass land behind the pane (middle wall, the floor strip, room 1 via the door).
    beyond = (clear.points[:, 0] > 3.55).sum() - (opaque.points[:, 0] > 3.55).sum()
    assert beyond > 0.7 * is_pane[opaque.triangle].sum()


def test_registration_error_moves_each_station_rigidly():
    house = two_room_house()
    ok = _scan(house, **CLEAN)
    bad = _scan(house, registration_sigma_m=0.03, registration_sigma_deg=0.5, **CLEAN)
    d_ok, d_bad = _distance_to_mesh(house, ok.points), _distance_to_mesh(house, bad.points)
    assert np.max(d_ok) < 1e-3
    assert np.median(d_bad) > 2e-3 and np.median(d_bad) < 0.1


def test_colours_follow_surfaces_and_rooms():
    house = two_room_house()
    lookup = RoomLookup(house)
    probe = np.array([[1.0, 1.0, 1.0], [6.0, 1.0, 1.0], [-2.0, 1.0, 1.0], [4.07, 1.6, 1.0]])
    assert lookup.room_index(probe).tolist() == [0, 1, -1, -1]
    pal = surface_palette(house, rng=np.random.default_rng(0))
    is_wall = house.triangle_class == SURFACE_CLASSES["wall"]
    assert (
        pal.needs_room[is_wall].all()
        and not pal.needs_room[~is_wall & (house.triangle_room >= 0)].any()
    )
    res = _scan(house, **CLEAN)
    cls = house.triangle_class[res.triangle]
    rgb = res.colors.astype(float) + 1.0
    chroma = rgb / rgb.sum(axis=1, keepdims=True)  # shading changes brightness, not chroma
    ceiling = chroma[cls == SURFACE_CLASSES["ceiling"]]
    # One paint over the whole ceiling: its chroma varies far less than the scan's as a whole.
    assert ceiling.std(axis=0).mean() < 0.7 * chroma.std(axis=0).mean()
    differ = [
        not np.allclose(*surface_palette(house, rng=np.random.default_rng(s)).class_room_rgb[2, :2])
        for s in range(5)
    ]
    assert all(differ)  # each room draws its own wall paint


def test_fixture_scene_has_ground_truth():
    scene = two_room_scene(points_target=20_000)
    assert len(scene.rooms) == 2 and len(scene.transitions) == 1 and len(scene.objects) == 1
    assert len(scene.points) > 15_000 and scene.colors is not None


def test_panorama_grid_matches_the_ray_budget():
    for n in (1_000, 100_000, 1_000_000):
        rows, cols, step = panorama_grid(n, tripod_cone_deg=35.0)
        assert 0.9 * n < rows * cols < 1.1 * n
        assert abs(cols * step - 2 * np.pi) < 0.1


def test_empty_house_gives_empty_scan():
    house = two_room_house()
    empty = dataclasses.replace(
        house,
        vertices=np.zeros((0, 3), np.float32),
        triangles=np.zeros((0, 3), np.int32),
        triangle_class=np.zeros(0, np.uint8),
        triangle_room=np.zeros(0, np.int32),
    )
    pts, cols = scan_house(empty, rng=np.random.default_rng(0), points_target=5_000)
    assert pts.shape == (0, 3) and pts.dtype == np.float32
    assert cols.shape == (0, 3) and cols.dtype == np.uint8


@pytest.mark.parametrize(
    "change, kwargs, message",
    [
        (
            {
                "scanner_positions": np.zeros((0, 3), np.float32),
                "scanner_rooms": np.zeros(0, np.int32),
            },
            {},
            "no scanner",
        ),
        ({}, {"unscanned_rooms": (0, 1)}, "unscanned"),
        (
            {
                "triangles": np.array([[0, 1, 10_000]], np.int32),
                "triangle_class": np.zeros(1, np.uint8),
                "triangle_room": np.zeros(1, np.int32),
            },
            {},
            "outside",
        ),
        ({"triangle_class": np.zeros(3, np.uint8)}, {}, "triangle_class"),
        ({"vertices": np.zeros((4, 2), np.float32)}, {}, "vertices"),
        ({}, {"points_target": 0}, "points_target"),
        ({}, {"outlier_share": 1.5}, "outlier_share"),
    ],
)
def test_malformed_input_raises_input_error(change, kwargs, message):
    house = dataclasses.replace(two_room_house(), **change)
    with pytest.raises(InputError, match=message):
        scan_house(house, rng=np.random.default_rng(0), **({"points_target": 1000} | kwargs))
