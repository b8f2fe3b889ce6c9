"""Level estimation: floors/ceilings, storeys, missing ceilings, tilt, and the level split."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from cloud_fixtures import _rect, add_noise, box_storey, house_points, tilt

from questmaps.errors import InputError
from questmaps.levels import correct_tilt, estimate_levels, first_indices, group_keys, split_levels
from questmaps.scene import Level

TOL = 0.02  # m


def _assert_levels(est: list[Level], true: list[Level], tol: float = TOL) -> None:
    assert len(est) == len(true), (est, true)
    for e, t in zip(est, true):
        assert abs(e.floor_z - t.floor_z) < tol, (e, t)
        if t.ceiling_z is None:
            assert e.ceiling_z is None, (e, t)
        else:
            assert e.ceiling_z is not None and abs(e.ceiling_z - t.ceiling_z) < tol, (e, t)
    assert [e.index for e in est] == list(range(len(est)))


@pytest.mark.parametrize("seed", range(6))
def test_single_storey_randomised(seed):
    rng = np.random.default_rng(100 + seed)
    height = float(rng.uniform(2.3, 3.6))
    base = float(rng.uniform(-20, 20))
    w, d = float(rng.uniform(5, 12)), float(rng.uniform(3, 9))
    pts, true = house_points(
        seed, height=height, base_z=base, size=(w, d), split_x=w * rng.uniform(0.3, 0.7),
        noise=float(rng.uniform(0.002, 0.015)), outliers=float(rng.uniform(0, 0.01)),
        density=float(rng.uniform(150, 600)),
    )
    _assert_levels(estimate_levels(pts), true)


def test_furniture_tops_are_not_floors():
    """Many tables and beds at one height (a large share of the floor area) stay furniture."""
    rng = np.random.default_rng(5)
    pts, true = house_points(5, size=(10.0, 8.0), split_x=5.0)
    tops = [
        _rect(rng, 300 * 2, x, x + 1.6, y, y + 1.2, 0.75, 0.75, 2)
        for x in (0.5, 2.5, 5.5, 7.5) for y in (0.5, 3.0, 5.5)
    ]  # 12 tables x 1.9 m² = 29% of the floor
    _assert_levels(estimate_levels(np.concatenate([pts, add_noise(rng, np.concatenate(tops), 0.005)])), true)


def test_no_ceiling_warns_and_does_not_crash(caplog):
    pts, true = house_points(1, ceiling=False)
    with caplog.at_level(logging.WARNING, logger="questmaps.levels"):
        est = estimate_levels(pts)
    _assert_levels(est, true)
    assert "no ceiling" in caplog.text


def test_ceiling_with_holes():
    pts, true = house_points(2, size=(8.0, 6.0))
    ceiling = np.abs(pts[:, 2] - 2.6) < 0.05
    holes = ((pts[:, 0] - 2.0) ** 2 + (pts[:, 1] - 3.0) ** 2 < 1.5**2) | (
        (pts[:, 0] - 6.0) ** 2 + (pts[:, 1] - 2.0) ** 2 < 1.2**2
    )
    _assert_levels(estimate_levels(pts[~(ceiling & holes)]), true)


@pytest.mark.parametrize(
    "storeys,slab,height", [(2, 0.25, 2.6), (2, 0.1, 2.5), (3, 0.3, 3.0), (2, 0.5, 2.8)]
)
def test_multi_storey_with_stairs(storeys, slab, height):
    pts, true = house_points(3, storeys=storeys, slab=slab, height=height, stairs=True, noise=0.01)
    _assert_levels(estimate_levels(pts), true)


def test_multi_storey_top_level_without_ceiling():
    rng = np.random.default_rng(4)
    low = box_storey(rng, floor_z=0.0, height=2.6)
    high = box_storey(rng, floor_z=2.85, height=2.6, ceiling=False)
    pts = add_noise(rng, np.concatenate([low, high]), 0.005)
    _assert_levels(estimate_levels(pts), [Level(0, 0.0, 2.6), Level(1, 2.85, None)])


def test_realistic_scan():
    pytest.importorskip("questmaps.synth.scan")
    from synth_fixtures import two_room_scene

    scene = two_room_scene(points_target=40_000, seed=1)
    _assert_levels(estimate_levels(scene.points), scene.levels)


@pytest.mark.parametrize("degrees,axis", [(1.0, (1, 0, 0)), (3.0, (0.3, 1, 0)), (5.0, (1, -0.6, 0))])
def test_correct_tilt(degrees, axis):
    pts, true = house_points(6, storeys=2, size=(9.0, 6.0), split_x=4.0)
    tilted, rot = tilt(pts, degrees, axis)
    # untouched, a tilted scan smears its floor over tens of centimetres
    smeared = estimate_levels(tilted)
    assert len(smeared) != len(true) or any(
        abs(e.floor_z - t.floor_z) > TOL or e.ceiling_z is None or abs(e.ceiling_z - t.ceiling_z) > TOL
        for e, t in zip(smeared, true)
    )
    levelled, est_rot = correct_tilt(tilted)
    residual = np.degrees(np.arccos(np.clip((est_rot @ rot)[2, 2], -1, 1)))
    assert residual < 0.1
    np.testing.assert_allclose(levelled, tilted @ est_rot.T, atol=1e-4)
    # a rotation about the origin: the storey heights come back near the truth
    _assert_levels(estimate_levels(levelled), true, tol=0.05)


def test_correct_tilt_keeps_level_scans():
    pts, _ = house_points(7)
    out, rot = correct_tilt(pts)
    assert out is pts
    np.testing.assert_array_equal(rot, np.eye(3))


def test_deterministic():
    pts, _ = house_points(8, storeys=2, noise=0.01, outliers=0.01)
    assert estimate_levels(pts) == estimate_levels(pts.copy())
    _, ra = correct_tilt(tilt(pts, 2.0)[0])
    _, rb = correct_tilt(tilt(pts, 2.0)[0])
    np.testing.assert_array_equal(ra, rb)


def test_bad_input():
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        estimate_levels(np.zeros((100, 2), np.float32))
    with pytest.raises(InputError, match="too few"):
        estimate_levels(np.zeros((0, 3), np.float32))
    rng = np.random.default_rng(0)
    wall = add_noise(rng, _rect(rng, 20_000, 0, 0, 0, 6, 0, 2.6, 0), 0.003)  # one vertical plane
    with pytest.raises(InputError, match="no floor"):
        estimate_levels(wall)
    with pytest.raises(InputError, match="too few"):
        correct_tilt(np.zeros((3, 3), np.float32))


def test_split_levels_partitions_points():
    pts, _ = house_points(9, storeys=3, stairs=True)
    levels = estimate_levels(pts)
    parts = split_levels(pts, levels)
    assert len(parts) == 3
    every = np.concatenate(parts)
    assert len(every) == len(pts) and len(np.unique(every)) == len(pts)
    for lv, idx in zip(levels, parts):
        z = pts[idx, 2]
        assert z.min() >= lv.floor_z - 0.3 or lv.index == 0
        assert z.max() <= lv.ceiling_z + 0.3 or lv.index == len(levels) - 1
        assert np.mean(np.abs(z - lv.floor_z) < 0.05) > 0.1  # its floor is in it
    # the order of the input levels is kept
    rev = split_levels(pts, levels[::-1])
    for a, b in zip(rev, parts[::-1]):
        np.testing.assert_array_equal(np.sort(a), np.sort(b))


def test_split_levels_without_ceiling_and_errors():
    pts = np.array([[0, 0, z] for z in (-1.0, 0.5, 2.7, 2.85, 3.5, 9.0)], np.float32)
    parts = split_levels(pts, [Level(0, 0.0, None), Level(1, 2.85, None)])
    assert parts[0].tolist() == [0, 1, 2] and parts[1].tolist() == [3, 4, 5]  # cut at 2.75
    one = split_levels(pts, [Level(0, 0.0, 2.6)])
    assert one[0].tolist() == list(range(6))
    with pytest.raises(InputError, match="no levels"):
        split_levels(pts, [])
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        split_levels(pts[:, :2], [Level(0, 0.0, 2.6)])


@pytest.mark.parametrize("seed", [3, 30, 51])
def test_generated_scenes_tilted(seed):
    """Scanned synthetic houses (one and two storeys, sparse 60 k-point scans), tilted 2-5°."""
    from questmaps.synth.generate import generate_scene

    scene = generate_scene(seed, difficulty={"points_target": 60_000}, threads=1,
                           two_storey_share=0.5)
    rng = np.random.default_rng(seed)
    axis = (*rng.normal(size=2), 0.0)
    tilted, _ = tilt(scene.points, float(rng.uniform(2, 5)), axis)
    levelled, _ = correct_tilt(tilted)
    _assert_levels(estimate_levels(levelled), scene.levels, tol=0.05)


def test_rotation_to_z_is_scipys_smallest_rotation():
    from scipy.spatial.transform import Rotation

    from questmaps.levels import _rotation_to_z

    rng = np.random.default_rng(5)
    for n in [*rng.normal(size=(20, 3)), np.array([0.0, 0.01, 1.0]), np.array([0.3, 0.0, -1.0])]:
        got = _rotation_to_z(n)
        u = n / np.linalg.norm(n) * (1 if n[2] >= 0 else -1)
        axis = np.cross(u, [0.0, 0.0, 1.0])
        ref = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.arctan2(np.linalg.norm(axis), u[2])).as_matrix()
        np.testing.assert_allclose(got, ref, atol=1e-12)
        np.testing.assert_allclose(got @ u, [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_array_equal(_rotation_to_z(np.array([0.0, 0.0, 2.0])), np.eye(3))


def test_first_indices_are_the_first_occurrences_group_keys_gives():
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 1000, 100_003):
        key = rng.integers(0, max(2, n // 4), n).astype(np.int64)
        assert np.array_equal(first_indices(key.copy()), group_keys(key)[1])
        assert np.array_equal(group_keys(key)[1], np.unique(key, return_index=True)[1])
    # keys that cannot be packed (negative, too large) take np.unique's way
    for key in (np.array([5, -1, 5, 3]), np.array([2**61, 1, 2**61, 7])):
        assert np.array_equal(first_indices(key.astype(np.int64)), np.unique(key, return_index=True)[1])
