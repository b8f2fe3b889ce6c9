"""Rendered RGB-D frames of generated houses: geometry, instances, sensor faults, drift, walk."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from synth_fixtures import HEIGHT, TABLE_CENTER, TABLE_HALF, two_room_house

from questmaps.errors import InputError
from questmaps.io.frames import FrameStats, iter_frames, pose_problem
from questmaps.scene import Scene
from questmaps.synth.render import (
    RenderConfig,
    camera_matrix,
    drifted_poses,
    house_for_scene,
    render_house_frames,
    render_scene_frames,
    triangle_instances,
)
from questmaps.synth.walk import inside_room, plan_walk, visit_order

W, H = 80, 60
CLEAN = dict(width=W, height=H, frames_per_room=6, views_per_object=0, depth_noise_sigma=0.0,
             missing_depth_share=0.0, pose_drift_m=0.0, pose_drift_deg=0.0, threads=1)


@pytest.fixture(scope="module")
def house():
    return two_room_house()


@pytest.fixture(scope="module")
def clean_frames(house):
    return list(render_house_frames(house, **CLEAN))


def _world_points(frame):
    v, u = np.nonzero(np.isfinite(frame.depth_m))
    d = frame.depth_m[v, u].astype(np.float64)
    K = frame.K
    cam = np.c_[(u - K[0, 2]) / K[0, 0] * d, (v - K[1, 2]) / K[1, 1] * d, d]
    return cam @ frame.pose[:3, :3].T + frame.pose[:3, 3], v, u


def test_frames_cover_every_room_with_rigid_poses(house, clean_frames):
    assert len(clean_frames) == 2 * CLEAN["frames_per_room"]
    for f in clean_frames:
        assert f.color.shape == (H, W, 3) and f.color.dtype == np.uint8
        assert f.depth_m.shape == (H, W) and f.depth_m.dtype == np.float32
        assert f.instances.dtype == np.uint16
        assert pose_problem(f.pose) is None
        np.testing.assert_allclose(f.K, camera_matrix(W, H, RenderConfig.fov_deg))


def test_depth_back_projects_onto_the_house(clean_frames):
    for f in clean_frames:
        pts, _, _ = _world_points(f)
        assert len(pts) > 0.9 * W * H  # a closed house: nearly every pixel has depth
        assert pts[:, 2].min() > -0.01 and pts[:, 2].max() < HEIGHT + 0.01
        assert pts[:, 0].min() > -0.2 and pts[:, 0].max() < 7.35


def test_instances_mark_the_table_and_only_it(house, clean_frames):
    table_id = house.objects[0].object_id + 1
    seen = 0
    for f in clean_frames:
        assert set(np.unique(f.instances)) <= {0, table_id}
        pts, v, u = _world_points(f)
        on_table = f.instances[v, u] == table_id
        seen += on_table.sum()
        if on_table.any():
            local = np.abs(pts[on_table] - TABLE_CENTER) - TABLE_HALF
            assert local.max() < 0.02  # every table pixel lies on the table's box
    assert seen > 0


def test_triangle_instances(house):
    ids = triangle_instances(house)
    furn = house.triangle_class == 5
    assert (ids[furn] == house.objects[0].object_id + 1).all() and (ids[~furn] == 0).all()


def test_triangle_instances_of_a_box_sunk_into_another(house):
    """A cushion sunk into a table top: the table's faces stay the table's, though the centroid
    of each top-face triangle lies inside the cushion's box."""
    from questmaps.scene import ObjectGT
    from questmaps.synth.mesh import MeshBuilder

    centre = np.array([TABLE_CENTER[0], TABLE_CENTER[1], 2 * TABLE_HALF[2]])
    half = np.array([0.35, 0.3, 0.08])
    mesh = MeshBuilder()
    mesh.add_box_rot(centre, np.eye(3), half, "furniture", 0)
    v, t, cls, room = mesh.arrays()
    n_old = len(house.triangles)
    cushion = ObjectGT(1, 0, 0, "cushion", centre, np.eye(3), half)
    both = dataclasses.replace(
        house, vertices=np.concatenate([house.vertices, v.astype(np.float32)]),
        triangles=np.concatenate([house.triangles, t.astype(np.int32) + len(house.vertices)]),
        triangle_class=np.concatenate([house.triangle_class, cls]),
        triangle_room=np.concatenate([house.triangle_room, room]),
        objects=[*house.objects, cushion])
    ids = triangle_instances(both)
    table = np.flatnonzero(house.triangle_class == 5)
    assert (ids[table] == 1).all()
    assert (ids[n_old:] == 2).all()


def test_sensor_faults(house, clean_frames):
    noisy = list(render_house_frames(house, **(CLEAN | dict(depth_noise_sigma=0.01,
                                                            missing_depth_share=0.1))))
    for a, b in zip(clean_frames, noisy):
        assert np.array_equal(a.instances, b.instances)
        np.testing.assert_allclose(a.pose, b.pose)
        miss_a, miss_b = np.isnan(a.depth_m).mean(), np.isnan(b.depth_m).mean()
        assert miss_b >= miss_a + 0.09
        both = np.isfinite(a.depth_m) & np.isfinite(b.depth_m)
        err = (b.depth_m - a.depth_m)[both]
        assert 0.0 < np.abs(err).mean() < 0.2


def test_pose_drift_grows_with_distance(house, clean_frames):
    drifted = list(render_house_frames(house, **(CLEAN | dict(pose_drift_m=0.05,
                                                              pose_drift_deg=1.0))))
    np.testing.assert_allclose(drifted[0].pose, clean_frames[0].pose)
    for a, b in zip(clean_frames, drifted):
        np.testing.assert_array_equal(a.depth_m, b.depth_m)  # images come from the true pose
        assert pose_problem(b.pose) is None
    err = [np.linalg.norm(a.pose[:3, 3] - b.pose[:3, 3]) for a, b in zip(clean_frames, drifted)]
    assert err[-1] > 0.0 and max(err[len(err) // 2:]) > max(err[:2])


def test_drifted_poses_without_drift_are_the_true_ones():
    poses = np.repeat(np.eye(4)[None], 3, axis=0)
    out = drifted_poses(poses, np.ones(3), drift_m=0.0, drift_deg=0.0,
                        rng=np.random.default_rng(0))
    np.testing.assert_array_equal(out, poses)
    with pytest.raises(InputError, match="drift must be >= 0"):
        drifted_poses(poses, np.ones(3), drift_m=-1.0, drift_deg=0.0, rng=np.random.default_rng(0))


def test_deterministic_per_seed(house, clean_frames):
    again = list(render_house_frames(house, **CLEAN))
    other = list(render_house_frames(house, **(CLEAN | dict(seed=1))))
    assert all(np.array_equal(a.color, b.color) for a, b in zip(clean_frames, again))
    assert not all(np.allclose(a.pose, b.pose) for a, b in zip(clean_frames, other))


def test_walk_stays_inside_rooms_and_visits_all(house):
    assert visit_order(house.rooms, house.transitions) == [0, 1]
    walk = plan_walk(house.rooms, house.transitions, house.objects, house.levels,
                     frames_per_room=10, camera_height_m=1.45, pitch_deg=-20.0,
                     rng=np.random.default_rng(0))
    rooms = {r.room_id: r for r in house.rooms}
    assert [p.room_id for p in walk] == [0] * 10 + [1] * 10
    assert all(inside_room(p, rooms[p.room_id]) for p in walk)
    tx, ty, _ = TABLE_CENTER
    assert all(abs(p.position[0] - tx) > TABLE_HALF[0] or abs(p.position[1] - ty) > TABLE_HALF[1]
               for p in walk)
    assert walk[0].walked_m == 0.0 and walk[10].walked_m > 0.5  # through the doorway
    yaw = np.unwrap([p.yaw for p in walk[:10]])
    assert abs(yaw[-1] - yaw[0]) > np.pi  # looks around


def test_walk_films_each_object_from_several_sides_and_heights(house):
    walk = plan_walk(house.rooms, house.transitions, house.objects, house.levels,
                     frames_per_room=6, camera_height_m=1.45, pitch_deg=-20.0,
                     rng=np.random.default_rng(0), views_per_object=3, height_range_m=(1.0, 1.7))
    rooms = {r.room_id: r for r in house.rooms}
    assert len(walk) == 12 + 3 * len(house.objects)
    views = [p for p in walk if p.room_id == 0][6:]  # the table's room: its look-round, then the table
    assert all(inside_room(p, rooms[p.room_id]) for p in walk)
    assert all(1.0 - 1e-9 <= p.position[2] <= 1.7 + 1e-9 for p in views)
    assert np.ptp([p.position[2] for p in views]) > 0.2  # heights spread
    centre = np.asarray(TABLE_CENTER)
    bearings = []
    for p in views:
        d = centre - p.position
        assert abs(np.angle(np.exp(1j * (np.arctan2(d[1], d[0]) - p.yaw)))) < 0.3  # aimed at it
        assert abs(np.arctan2(d[2], np.hypot(d[0], d[1])) - p.pitch) < 0.3
        bearings.append(np.arctan2(-d[1], -d[0]))
    spread = np.abs(np.angle(np.exp(1j * (np.array(bearings)[:, None] - np.array(bearings)[None]))))
    assert spread.max() > np.deg2rad(60)  # from several sides
    assert all(p.walked_m > 0 for p in views)
    none = plan_walk(house.rooms, house.transitions, house.objects, house.levels, frames_per_room=6,
                     camera_height_m=1.45, pitch_deg=-20.0, rng=np.random.default_rng(0))
    assert len(none) == 12


def test_render_scene_frames_writes_a_readable_folder(house, tmp_path):
    out = render_scene_frames(house, tmp_path / "scene", width=W, height=H, frames_per_room=3,
                              views_per_object=0, progress=False, threads=1)
    assert out == tmp_path / "scene" / "frames"
    stats = FrameStats()
    frames = list(iter_frames(tmp_path / "scene", stats=stats))
    assert len(frames) == 6 and stats.read == 6
    assert 0.0 < stats.missing_depth_share < 0.2
    assert any((f.instances > 0).any() for f in frames)


def test_generated_scene_is_rebuilt(tmp_path):
    from questmaps.synth.build import build_house

    built = build_house(seed=2, max_rooms=5)
    scene = Scene(scene_id="s", points=np.zeros((0, 3), np.float32), rooms=built.rooms,
                  objects=built.objects, meta={"seed": 2, "style": built.meta["style"]})
    again = house_for_scene(scene, max_rooms=5)
    np.testing.assert_array_equal(again.vertices, built.vertices)
    wrong = dataclasses.replace(scene, meta={"seed": 4, "style": built.meta["style"]})
    with pytest.raises(InputError, match="differs from the scene"):
        house_for_scene(wrong, max_rooms=5)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(frames_per_room=0), "frames_per_room must be >= 1"),
        (dict(missing_depth_share=1.0), "missing_depth_share"),
        (dict(fov_deg=0.0), "fov_deg"),
        (dict(width=0), "image size"),
        (dict(views_per_object=-1), "views_per_object"),
        (dict(views_per_object=2, view_height_min_m=1.8, view_height_max_m=1.2), "view_height_min_m"),
    ],
)
def test_bad_settings(house, kwargs, message):
    with pytest.raises(InputError, match=message):
        list(render_house_frames(house, **(CLEAN | kwargs)))


def test_bad_inputs(house, tmp_path):
    with pytest.raises(InputError, match="unknown frames setting"):
        render_scene_frames(house, tmp_path, fps=3)
    bare = Scene(scene_id="scan", points=np.zeros((1, 3), np.float32))
    with pytest.raises(InputError, match="only be rendered for generated scenes"):
        render_scene_frames(bare, tmp_path)
    with pytest.raises(InputError, match="expected a Scene or a House"):
        render_scene_frames("house", tmp_path)
    empty = dataclasses.replace(house, rooms=[])
    with pytest.raises(InputError, match="no rooms"):
        list(render_house_frames(empty, **CLEAN))
    broken = dataclasses.replace(house, triangle_class=house.triangle_class[:-1])
    with pytest.raises(InputError, match="triangle_class"):
        list(render_house_frames(broken, **CLEAN))


def test_split_long_triangles():
    from questmaps.synth.render import split_long_triangles

    tri = np.array([[[0, 0, 0], [5, 0, 0], [0, 1, 0]], [[0, 0, 1], [0.5, 0, 1], [0, 0.5, 1]]], float)
    out, parent = split_long_triangles(tri, 2.0)
    edges = np.linalg.norm(out[:, [1, 2, 0]] - out, axis=2)
    assert edges.max() <= 2.0 and parent.tolist().count(1) == 1 and (parent == 0).sum() == 16

    def area(t):
        return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)

    assert area(out[parent == 0]).sum() == pytest.approx(area(tri[:1])[0])
    empty, none = split_long_triangles(np.zeros((0, 3, 3)), 2.0)
    assert empty.shape == (0, 3, 3) and none.shape == (0,)


def test_walker_keeps_clear_of_door_leaves():
    from shapely.geometry import Point

    from questmaps.synth.render import door_leaf_footprints

    closed = two_room_house(door_kind="door_closed")
    leaves = door_leaf_footprints(closed)
    x0, y0, x1, y1 = leaves.bounds
    assert 4.0 <= x0 < x1 <= 4.15 and 1.19 <= y0 < y1 <= 2.11
    assert door_leaf_footprints(two_room_house()).is_empty
    walk = plan_walk(closed.rooms, closed.transitions, closed.objects, closed.levels,
                     frames_per_room=8, camera_height_m=1.45, pitch_deg=-20.0,
                     rng=np.random.default_rng(0), obstacles=leaves)
    assert min(leaves.distance(Point(*p.position[:2])) for p in walk) > 0.25
