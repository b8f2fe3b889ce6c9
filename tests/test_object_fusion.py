"""The ConceptGraphs-style 3D object map: lifting, boxes, association, merging, filtering."""

from __future__ import annotations

from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from object_fixtures import (
    TWO_BOXES,
    class_feature,
    detections_from_instances,
    gt_boxes,
    look_at,
    render_frames,
)

from questmaps.config import ObjectMapConfig, build_section
from questmaps.errors import InputError
from questmaps.io.frames import Frame, intrinsics_matrix
from questmaps.objects.boxes import OrientedBox, box_from_corners, box_iou_matrix, fit_gravity_box
from questmaps.objects.detections import Detection2D
from questmaps.objects.fusion import _keep_seen, _Obj, _post_merge, fuse, object_box
from questmaps.objects.lift import (
    backproject,
    dbscan_labels,
    largest_cluster,
    median_depth,
    voxel_downsample,
)


@pytest.fixture(scope="module")
def frames() -> list[Frame]:
    return render_frames(n_views=8)


def _pairs(frames, **kw):
    return [(f, detections_from_instances(f, **kw)) for f in frames]


# --- lifting ---------------------------------------------------------------------------------

def test_backproject_puts_a_wall_at_its_depth_in_the_world():
    K = intrinsics_matrix(50.0, 50.0, 20.0, 15.0)
    depth = np.full((30, 40), 2.0, np.float32)
    depth[0, :] = np.nan  # missing depth gives no point
    depth[1, :] = 0.0
    pose = look_at([0.0, 0.0, 1.0], [0.0, 5.0, 1.0])  # looking along +y
    pts = backproject(depth, np.ones_like(depth, bool), K, pose)
    assert len(pts) == 28 * 40
    assert np.allclose(pts[:, 1], 2.0, atol=1e-5)  # the wall is 2 m ahead
    centre = backproject(depth, _pixel(30, 40, 15, 20), K, pose)
    assert np.allclose(centre, [[0.0, 2.0, 1.0]], atol=1e-5)  # principal point -> the optical axis


def _pixel(h, w, r, c):
    m = np.zeros((h, w), bool)
    m[r, c] = True
    return m


def test_voxel_downsample_averages_each_voxel():
    pts = np.array([[0.01, 0.01, 0.01], [0.02, 0.02, 0.02], [0.5, 0.5, 0.5]], np.float32)
    out = voxel_downsample(pts, 0.025)
    assert len(out) == 2
    assert np.allclose(sorted(out[:, 0]), [0.015, 0.5])
    assert voxel_downsample(np.zeros((0, 3), np.float32), 0.025).shape == (0, 3)
    # a further column (the range a point was seen from) is averaged, not used to place the point
    with_range = np.c_[pts, [1.0, 3.0, 7.0]].astype(np.float32)
    out = voxel_downsample(with_range, 0.025)
    assert out.shape == (2, 4)
    assert np.allclose(out[np.argsort(out[:, 0]), 3], [2.0, 7.0])
    assert voxel_downsample(np.zeros((0, 4), np.float32), 0.025).shape == (0, 4)
    assert dbscan_labels(with_range, eps=0.1, min_points=1).tolist() == dbscan_labels(pts, eps=0.1, min_points=1).tolist()


@pytest.mark.parametrize("size", [5, 7])
def test_median_depth_cuts_noise_keeps_edges_and_holes(size):
    """A wall at 4 m with a box face at 3 m in front of it, depth noise of 8 cm: the filtered depth
    has a fraction of the noise, the face's edge stays on its column, missing pixels stay missing."""
    rng = np.random.default_rng(0)
    true = np.full((60, 80), 4.0, np.float32)
    true[:, 40:] = 3.0
    noisy = true + rng.normal(0, 0.08, true.shape).astype(np.float32)
    noisy[10:13, 10:13] = np.nan
    out = median_depth(noisy, size)
    inner = np.zeros_like(true, bool)
    inner[size:-size, size:-size] = True
    inner[:, 40 - size:40 + size] = False
    inner[5:20, 5:20] = False
    err_in, err_out = np.abs(noisy - true)[inner], np.abs(out - true)[inner]
    assert np.mean(err_out) < 0.5 * np.mean(err_in)
    assert np.all(np.abs(out[20:40, 30:39] - 4.0) < 0.3) and np.all(np.abs(out[20:40, 41:50] - 3.0) < 0.3)
    assert np.isnan(out[10:13, 10:13]).all() and out.dtype == np.float32
    assert median_depth(noisy, 0) is noisy and median_depth(noisy, 1) is noisy


def test_depth_median_window_must_be_odd():
    with pytest.raises(InputError, match="depth_median_px"):
        ObjectMapConfig(depth_median_px=4)
    assert "depth_median_px" not in ObjectMapConfig().fuse_kwargs()


def test_largest_cluster_drops_a_far_blob():
    rng = np.random.default_rng(0)
    big = rng.uniform(0, 0.3, (400, 3)).astype(np.float32)
    small = rng.uniform(2, 2.1, (40, 3)).astype(np.float32)
    kept = largest_cluster(np.concatenate([big, small]), eps=0.1, min_points=10)
    assert len(kept) == 400 and kept.max() < 1.0
    noise = rng.uniform(0, 100, (30, 3)).astype(np.float32)  # all noise: unchanged
    assert len(largest_cluster(noise, eps=0.1, min_points=10)) == 30


def test_dbscan_finds_surfaces_apart_and_leaves_stray_points_as_noise():
    # two 2.5 cm grids (a table top and a wall patch 0.5 m away) and points far from anything
    g = np.stack(np.meshgrid(np.arange(20), np.arange(12)), -1).reshape(-1, 2) * 0.025
    top = np.c_[g, np.full(len(g), 0.75)]
    wall = np.c_[np.full(len(g), 1.0), g[:, 0], g[:, 1] + 0.5]
    stray = np.array([[5.0, 5.0, 5.0], [-5.0, 0.0, 1.0]])
    labels = dbscan_labels(np.concatenate([top, wall, stray]), eps=0.1, min_points=10)
    a, b, c = labels[:len(top)], labels[len(top):len(top) + len(wall)], labels[-2:]
    assert len(set(a)) == 1 and len(set(b)) == 1 and a[0] >= 0 and b[0] >= 0 and a[0] != b[0]
    assert (c == -1).all()
    assert dbscan_labels(np.zeros((0, 3)), eps=0.1, min_points=10).shape == (0,)
    # a chain of points closer than eps is one cluster, a gap wider than eps splits it
    line = np.c_[np.r_[np.arange(30) * 0.04, 3.0 + np.arange(30) * 0.04], np.zeros((60, 2))]
    labels = dbscan_labels(line, eps=0.1, min_points=3)
    assert len(set(labels[:30])) == 1 and len(set(labels[30:])) == 1 and labels[0] != labels[-1]


# --- boxes -----------------------------------------------------------------------------------

def test_gravity_box_recovers_a_turned_box():
    box = OrientedBox.from_yaw([1.0, 2.0, 0.5], [1.2, 0.4, 1.0], 0.6)
    fit = fit_gravity_box(box.corners())
    assert np.allclose(fit.extent, [1.2, 0.4, 1.0], atol=1e-6)
    assert np.allclose(fit.center, box.center, atol=1e-6)
    assert box_iou_matrix([fit], [box])[0, 0] == pytest.approx(1.0, abs=1e-6)
    again = box_from_corners(box.corners()[::-1])
    assert box_iou_matrix([again], [box])[0, 0] == pytest.approx(1.0, abs=1e-6)


def test_box_iou_values_and_degenerate_cases():
    a = OrientedBox.from_yaw([0, 0, 0], [2, 2, 2])
    b = OrientedBox.from_yaw([1, 0, 0], [2, 2, 2])
    far = OrientedBox.from_yaw([10, 0, 0], [2, 2, 2])
    iou = box_iou_matrix([a], [b, far])
    assert iou[0, 0] == pytest.approx(1 / 3)
    assert iou[0, 1] == 0.0
    assert box_iou_matrix([], [a]).shape == (0, 1)
    flat = fit_gravity_box(np.array([[0.0, 0.0, 0.0]]))  # one point still gets a box
    assert flat.volume > 0
    with pytest.raises(InputError):
        fit_gravity_box(np.zeros((0, 3)))
    with pytest.raises(InputError):
        box_from_corners(np.random.default_rng(0).normal(size=(8, 3)))


@pytest.mark.parametrize("spread", [40.0, 2.0])  # boxes mostly apart, and all on top of each other
def test_box_overlaps_are_those_of_every_pair(spread):
    import shapely

    from questmaps.objects.boxes import box_overlap_matrices

    rng = np.random.default_rng(4)
    boxes = [OrientedBox.from_yaw(rng.uniform([0, 0, 0], [spread, spread, 1.0]), rng.uniform(0.1, 2.0, 3),
                                  rng.uniform(0, np.pi)) for _ in range(120)]
    inter, vol, vol_b = box_overlap_matrices(boxes, boxes[:50])
    fp = np.array([b.footprint() for b in boxes], dtype=object)
    z = np.array([b.z_range() for b in boxes])
    dz = np.clip(np.minimum(z[:, None, 1], z[None, :50, 1]) - np.maximum(z[:, None, 0], z[None, :50, 0]), 0, None)
    every = shapely.area(shapely.intersection(fp[:, None], fp[None, :50])) * dz
    assert np.allclose(inter, every, atol=1e-12) and (every > 0).any()
    assert np.allclose(vol, [b.volume for b in boxes]) and np.allclose(vol_b, vol[:50])


# --- fusion ----------------------------------------------------------------------------------

def test_two_boxes_seen_from_eight_poses_fuse_into_two_objects(frames):
    omap = fuse(_pairs(frames))
    assert len(omap) == 2 and omap.dim == 16
    by_caption = {o.caption: o for o in omap.objects}
    assert set(by_caption) == {"table", "chair"}
    iou = box_iou_matrix([by_caption[c].box for c, *_ in TWO_BOXES], gt_boxes())
    assert np.diag(iou).min() > 0.85 and iou[0, 1] == iou[1, 0] == 0.0
    for i, (cat, centre, *_rest) in enumerate(TWO_BOXES):
        obj = by_caption[cat]
        assert obj.detections == 8
        assert obj.source_id == i + 1 and obj.sources == {i + 1: 8}
        assert np.linalg.norm(obj.centroid[:2] - np.asarray(centre)[:2]) < 0.1
        assert abs(np.linalg.norm(obj.feature) - 1) < 1e-5
    assert omap.stats["new_objects"] == 2 and omap.stats["merged_detections"] == 14


def test_empty_inputs_give_an_empty_map(frames):
    assert len(fuse([])) == 0 and fuse([]).dim == 0
    omap = fuse([(f, []) for f in frames])
    assert len(omap) == 0 and omap.stats["frames"] == len(frames)


def test_bad_frames_and_detections_are_skipped_and_counted(frames):
    f0 = frames[0]
    nan_pose = replace(f0, pose=np.full((4, 4), np.nan))
    sheared = f0.pose.copy()
    sheared[:3, :3] *= 1.5
    non_rigid = replace(f0, pose=sheared)
    no_depth = replace(f0, depth_m=np.full_like(f0.depth_m, np.nan))
    bad_k = replace(f0, K=intrinsics_matrix(100.0, 100.0, 5000.0, 60.0))
    good = detections_from_instances(f0)
    wrong_shape = Detection2D(mask=np.ones((5, 5), bool), confidence=1.0, feature=class_feature(0), caption="x")
    zero_feat = Detection2D(mask=good[0].mask, confidence=1.0, feature=np.zeros(16, np.float32))
    tiny = replace(good[0], mask=np.zeros_like(good[0].mask))
    omap = fuse([(nan_pose, good), (non_rigid, good), (no_depth, good), (bad_k, good),
                 (f0, [wrong_shape, zero_feat, tiny])], min_detections=1)
    s = omap.stats
    assert len(omap) == 0
    assert s["frame_skipped_nan_pose"] == 1 and s["frame_skipped_non_rigid_pose"] == 1
    assert s["frame_skipped_no_depth"] == 1 and s["frame_skipped_bad_intrinsics"] == 1
    assert s["detection_skipped_mask_shape"] == 1 and s["detection_skipped_bad_feature"] == 1
    assert s["detection_skipped_few_points"] == 1


def test_features_of_another_width_are_refused(frames):
    a = detections_from_instances(frames[0])
    b = detections_from_instances(frames[1], dim=8)
    with pytest.raises(InputError, match="width 8"):
        fuse([(frames[0], a), (frames[1], b)])


def test_objects_seen_too_rarely_are_dropped(frames):
    pairs = _pairs(frames[:2])
    assert len(fuse(pairs, min_detections_alone=0)) == 0  # two detections each, three needed
    assert len(fuse(pairs, min_detections=2)) == 2
    # seen twice, each box meets no well-seen object's: kept alone; once is too few even alone
    omap = fuse(pairs)
    assert len(omap) == 2 and omap.stats["kept_alone"] == 2
    assert len(fuse(_pairs(frames[:1]))) == 0


def test_a_rarely_seen_object_is_kept_only_away_from_well_seen_ones():
    rng = np.random.default_rng(0)
    feature = class_feature(0, 16)

    def obj(lo, hi, n_det):
        pts = rng.uniform(lo, hi, (300, 3))
        return _Obj(np.c_[pts, np.full(len(pts), 2.0)].astype(np.float32), feature, n_det, Counter(["x"]),
                    Counter([1]))

    sofa = obj([0.0, 0.0, 0.0], [2.0, 0.9, 0.8], 12)
    its_side = obj([1.9, 0.1, 0.1], [2.3, 0.8, 0.7], 2)  # a view of its end that did not join it
    picture = obj([4.0, 0.0, 1.2], [4.8, 0.03, 1.8], 2)  # two frames of the walk, nothing near
    glimpse = obj([6.0, 0.0, 0.0], [6.5, 0.5, 0.5], 1)
    kw = dict(min_detections=3, min_points=0, box_kw={})
    kept, alone = _keep_seen([sofa, its_side, picture, glimpse], alone=2, **kw)
    assert kept == [sofa, picture] and alone == 1
    assert _keep_seen([sofa, its_side, picture, glimpse], alone=0, **kw) == ([sofa], 0)
    # with no well-seen object at all, every object seen twice stands alone
    assert _keep_seen([its_side, picture, glimpse], alone=2, **kw) == ([its_side, picture], 2)
    with pytest.raises(InputError, match="min_detections_alone"):
        ObjectMapConfig(min_detections_alone=-1)


def test_unlike_features_do_not_merge_and_captions_are_voted(frames):
    rng = np.random.default_rng(1)
    pairs = []
    for k, f in enumerate(frames):
        dets = detections_from_instances(f, rng=rng)
        # the table's caption is wrong once in four views; the vote keeps "table"
        dets = [replace(d, caption="desk") if d.caption == "table" and k % 4 == 0 else d for d in dets]
        pairs.append((f, dets))
    omap = fuse(pairs)
    table = next(o for o in omap.objects if o.source_id == 1)
    assert table.caption == "table" and table.captions == {"table": 6, "desk": 2}
    # with a feature orthogonal to the map's, the spatial overlap alone (<= 1) cannot reach 1.2
    odd = [(f, [replace(d, feature=class_feature(2 * fk + k, 64)) for k, d in enumerate(dets)])
           for fk, (f, dets) in enumerate(pairs)]
    assert len(fuse(odd, min_detections=1, merge_box_iou=0)) == 16
    # the last post-merge joins views of one box that fill one space whatever their features,
    # never views of the two boxes
    joined = fuse(odd, min_detections=1).objects
    assert len(joined) < 16 and sum(o.detections for o in joined) == 16
    assert all(len(o.sources) == 1 for o in joined)


def test_post_merge_joins_overlapping_alike_objects_only():
    rng = np.random.default_rng(0)
    patch = voxel_downsample(rng.uniform(0, 0.5, (3000, 3)).astype(np.float32), 0.025)
    part = patch[patch[:, 0] < 0.25]
    a = _Obj(patch.copy(), class_feature(0), 5, Counter(["sofa"]), Counter([1]))
    b = _Obj(part.copy(), class_feature(0, noise=0.2), 3, Counter(["couch"]), Counter([1]))
    merged, n = _post_merge([a, b], radius=0.025, overlap=0.7, cosine=0.7, voxel_m=0.025)
    assert n == 1 and len(merged) == 1 and merged[0].n_det == 8
    c = _Obj(part.copy(), class_feature(3), 3, Counter(["lamp"]), Counter([2]))
    kept, n = _post_merge([_Obj(patch.copy(), class_feature(0), 5, Counter(), Counter()), c],
                          radius=0.025, overlap=0.7, cosine=0.7, voxel_m=0.025)
    assert n == 0 and len(kept) == 2


# --- configuration ---------------------------------------------------------------------------

def test_params_section_matches_the_defaults():
    params = yaml.safe_load((Path(__file__).parents[1] / "params.yaml").read_text())
    assert build_section(ObjectMapConfig, params["object_map"], key="object_map") == ObjectMapConfig()
    assert set(ObjectMapConfig().fuse_kwargs()) <= set(fuse.__kwdefaults__)


def test_config_refuses_unknown_keys_and_wrong_types():
    with pytest.raises(InputError, match="unknown"):
        build_section(ObjectMapConfig, {"voxel": 0.1}, key="object_map")
    with pytest.raises(InputError, match="integer"):
        build_section(ObjectMapConfig, {"min_detections": 2.5}, key="object_map")
    with pytest.raises(InputError, match="number"):
        build_section(ObjectMapConfig, {"voxel_m": "fine"}, key="object_map")
    with pytest.raises(InputError, match="voxel_m"):
        build_section(ObjectMapConfig, {"voxel_m": 0}, key="object_map")
    assert build_section(ObjectMapConfig, {"max_depth_m": None, "voxel_m": 1}, key="object_map").voxel_m == 1.0


def test_box_overlap_post_merge_joins_two_sides_of_one_object():
    rng = np.random.default_rng(0)
    front = np.c_[rng.uniform(0, 1, 400), rng.uniform(0, 0.15, 400), rng.uniform(0, 1, 400)].astype(np.float32)
    side = np.c_[np.ones(400), rng.uniform(0, 1, 400), rng.uniform(0, 1, 400)].astype(np.float32)
    top = np.c_[rng.uniform(0.1, 0.9, 400), rng.uniform(0.05, 0.9, 400), np.full(400, 0.9)].astype(np.float32)

    def objs():
        return [_Obj(front.copy(), class_feature(0), 3, Counter(["desk"]), Counter([1])),
                _Obj(np.concatenate([side, top]), class_feature(0), 3, Counter(["desk"]), Counter([1]))]

    kw = dict(radius=0.025, overlap=0.7, cosine=0.7, voxel_m=0.025)
    assert _post_merge(objs(), **kw)[1] == 0  # no shared points: ConceptGraphs' rule keeps both
    merged, n = _post_merge(objs(), box_overlap=0.5, **kw)
    assert n == 1 and len(merged) == 1 and merged[0].n_det == 6


def test_box_iou_post_merge_joins_one_object_under_unlike_captions_only():
    rng = np.random.default_rng(0)
    fridge = rng.uniform([0, 0, 0], [0.7, 0.7, 1.8], (3000, 3)).astype(np.float32)
    sofa = rng.uniform([2, 0, 0], [4, 0.9, 0.8], (3000, 3)).astype(np.float32)
    cushion = rng.uniform([2.2, 0.1, 0.4], [2.7, 0.3, 0.8], (400, 3)).astype(np.float32)

    def objs():  # "fridge" and "wardrobe" detections of one fridge; a cushion on a sofa
        return [_Obj(fridge[:1500].copy(), class_feature(0), 5, Counter(["fridge"]), Counter([1])),
                _Obj(fridge[1500:].copy(), class_feature(3), 4, Counter(["wardrobe"]), Counter([1])),
                _Obj(sofa.copy(), class_feature(5), 6, Counter(["sofa"]), Counter([2])),
                _Obj(cushion.copy(), class_feature(7), 3, Counter(["cushion"]), Counter([3]))]

    kw = dict(radius=0.025, overlap=0.7, cosine=0.7, overlap_cosine=0.7, voxel_m=0.025)
    assert _post_merge(objs(), **kw)[1] == 0  # unlike features: the other rules keep all four
    merged, n = _post_merge(objs(), box_iou=0.5, **kw)
    assert n == 1 and len(merged) == 3
    assert sorted(o.n_det for o in merged) == [3, 6, 9]  # the fridge's two halves are one object
    # with the point-overlap merge off (merge_overlap 0), the box-IoU merge still runs
    merged, n = _post_merge(objs(), box_iou=0.5, **(kw | {"overlap": 0.0}))
    assert n == 1 and sorted(o.n_det for o in merged) == [3, 6, 9]


# --- the box of an object -------------------------------------------------------------------

def _plate(rng, n, depth_sigma, rng_m):
    """A 1 x 0.6 m picture in the plane y = 0, its points smeared along y by depth noise."""
    pts = np.c_[rng.uniform(0, 1, n), rng.normal(0, depth_sigma, n), rng.uniform(1.0, 1.6, n)]
    return np.c_[pts, np.full(n, rng_m)].astype(np.float32)


def test_box_comes_from_the_near_views_of_an_object():
    rng = np.random.default_rng(0)
    # seen from 1 m (noise 5 mm) and from 4 m (16 times the noise)
    pts = np.concatenate([_plate(rng, 600, 0.005, 1.0), _plate(rng, 600, 0.08, 4.0)])
    near = object_box(pts, range_ratio=2.0, outlier_std=0)
    every = object_box(pts, range_ratio=0, outlier_std=0)
    assert near.extent[1] < 0.05 < 0.2 < every.extent[1]
    assert np.allclose(near.extent[[0, 2]], [1.0, 0.6], atol=0.03)  # its face as large as before
    # every point seen from about the same range: the filter keeps them all
    alike = np.concatenate([_plate(rng, 600, 0.08, 4.0), _plate(rng, 600, 0.08, 5.0)])
    assert np.allclose(object_box(alike, range_ratio=2.0, outlier_std=0).extent,
                       object_box(alike, range_ratio=0, outlier_std=0).extent)
    # points without ranges (n, 3): the range filter is skipped
    assert np.allclose(object_box(pts[:, :3], range_ratio=2.0, outlier_std=0).extent, every.extent)


def test_box_leaves_stray_points_out():
    rng = np.random.default_rng(1)
    plate = _plate(rng, 1500, 0.003, 1.5)
    stray = np.array([[0.5, 0.4, 1.3, 1.5], [0.2, -0.3, 1.2, 1.5], [0.8, 0.0, 2.1, 1.5]], np.float32)
    pts = np.concatenate([plate, stray])
    kept = object_box(pts, range_ratio=0, outlier_std=2.0, outlier_neighbors=20)
    assert kept.extent[1] < 0.03 and kept.z_range()[1] < 1.61
    assert object_box(pts, range_ratio=0, outlier_std=0).extent[1] > 0.6
    assert len(fit_gravity_box(pts[:, :3]).extent) == 3
    # too few points for the filters: the box of every point
    few = pts[:5]
    assert np.allclose(object_box(few).extent, fit_gravity_box(few[:, :3]).extent)


def _rug(rng, n=4000, *, top=0.011, sigma=0.01):
    """A 1.4 x 1.0 m rug 1.1 cm thick on a floor at z 0, seen from above: its top surface with
    depth noise, and the feet of a chair standing on it (points up to 5 cm above it)."""
    xy = rng.uniform([-0.7, -0.5], [0.7, 0.5], (n, 2))
    z = top + rng.normal(0.0, sigma, n)
    feet = np.c_[rng.uniform(0.1, 0.15, (120, 2)), rng.uniform(top, top + 0.05, 120)]
    pts = np.concatenate([np.c_[xy, z], feet])
    return np.c_[pts, np.full(len(pts), 1.5)].astype(np.float32)


def test_a_flat_horizontal_object_gets_its_surface_as_its_top():
    rng = np.random.default_rng(3)
    pts = _rug(rng)
    truth = OrientedBox.from_yaw([0.0, 0.0, 0.0055], [1.4, 1.0, 0.011])
    flat = object_box(pts, flat_ratio=0.1)
    extremes = object_box(pts, flat_ratio=0)
    assert extremes.extent[2] > 0.05  # the noise and the feet as height
    assert flat.extent[2] < 0.03 and abs(flat.z_range()[1] - 0.011) < 0.004
    assert np.allclose(flat.extent[:2], extremes.extent[:2])  # the footprint is left as it was
    iou = box_iou_matrix([flat, extremes], [truth])[:, 0]
    assert iou[0] >= 0.25 > iou[1]
    # a table: its top seen from above, its legs below: over 15 cm tall, left as it was
    table = np.concatenate([_rug(rng, top=0.75, sigma=0.005),
                            np.c_[rng.uniform(-0.6, -0.55, (300, 2)), rng.uniform(0, 0.75, 300), np.full(300, 1.5)]])
    assert np.allclose(object_box(table.astype(np.float32), flat_ratio=0.1).extent,
                       object_box(table.astype(np.float32), flat_ratio=0).extent)
    # a bathtub seen from above: its floor, and its rim 19 cm higher: too tall to be a surface
    tub = np.concatenate([_rug(rng, top=0.4, sigma=0.005),
                          np.c_[rng.uniform(-0.7, 0.7, (150, 1)), np.full((150, 1), 0.5), np.full((150, 1), 0.59),
                                np.full((150, 1), 1.5)]]).astype(np.float32)
    assert object_box(tub, flat_ratio=0, base_share=0).extent[2] > 0.15
    assert np.allclose(object_box(tub, flat_ratio=0.1, base_share=0).extent,
                       object_box(tub, flat_ratio=0, base_share=0).extent)
    # a picture on a wall: thin across, tall: left as it was
    pic = _plate(rng, 1500, 0.003, 1.5)
    assert np.allclose(object_box(pic, flat_ratio=0.1).extent, object_box(pic, flat_ratio=0).extent)
    # a low box whose heights spread as much as it is wide (a stack of thin things): not a surface
    block = np.c_[rng.uniform(-0.04, 0.04, (800, 2)), rng.uniform(0, 0.08, 800), np.full(800, 1.5)].astype(np.float32)
    assert np.allclose(object_box(block, flat_ratio=0.1).extent, object_box(block, flat_ratio=0).extent)


def test_a_rug_merged_with_the_sofa_on_it_keeps_its_own_layer():
    rng = np.random.default_rng(5)
    rug = _rug(rng, n=4000)  # 1.4 x 1.0 m, 1.1 cm thick, on the floor at z 0
    # the sofa standing on it, seen from the front and above: its seat, back and front
    seat = np.c_[rng.uniform(-0.6, 0.6, (900, 1)), rng.uniform(-0.1, 0.4, (900, 1)), rng.normal(0.45, 0.005, (900, 1))]
    back = np.c_[rng.uniform(-0.6, 0.6, (600, 1)), rng.normal(0.45, 0.005, (600, 1)), rng.uniform(0.45, 0.85, (600, 1))]
    front = np.c_[rng.uniform(-0.6, 0.6, (500, 1)), rng.normal(-0.1, 0.005, (500, 1)), rng.uniform(0.05, 0.45, (500, 1))]
    sofa = np.c_[np.concatenate([seat, back, front]), np.full(2000, 1.5)].astype(np.float32)
    merged = np.concatenate([rug, sofa])
    truth = OrientedBox.from_yaw([0.0, 0.0, 0.0055], [1.4, 1.0, 0.011])
    layer = object_box(merged, floors=(0.0,))  # defaults: base_share 0.5
    whole = object_box(merged, floors=(0.0,), base_share=0)
    assert whole.extent[2] > 0.8  # the sofa's height
    assert layer.extent[2] < 0.03 and np.allclose(layer.extent[:2], [1.4, 1.0], atol=0.05)
    iou = box_iou_matrix([layer, whole], [truth])[:, 0]
    assert iou[0] >= 0.25 > iou[1]
    # the sofa alone, a wardrobe seen from the front, a table: not a layer on the floor
    wardrobe = np.c_[rng.uniform(-0.5, 0.5, (1500, 1)), rng.normal(0.0, 0.005, (1500, 1)), rng.uniform(0, 2.0, (1500, 1)),
                     np.full((1500, 1), 1.5)].astype(np.float32)
    table = np.concatenate([_rug(rng, top=0.75, sigma=0.005),
                            np.c_[rng.uniform(-0.6, -0.55, (300, 2)), rng.uniform(0, 0.75, 300), np.full(300, 1.5)]])
    for pts in (sofa, wardrobe, table.astype(np.float32)):
        assert np.allclose(object_box(pts, floors=(0.0,)).extent, object_box(pts, base_share=0).extent)
    # a layer that is under half of the points is left as it is
    half = np.concatenate([rug[:1500], sofa])
    assert np.allclose(object_box(half, floors=(0.0,), skirt_m=0).extent, object_box(half, base_share=0).extent)
    # the same points on no known floor: a wall cabinet's underside seen from below, or no storeys
    lifted = merged + np.array([0.0, 0.0, 1.4, 0.0], np.float32)
    assert object_box(lifted, floors=(0.0, 3.0)).extent[2] > 0.8
    assert object_box(merged).extent[2] > 0.8


def test_floor_points_reaching_out_past_furniture_stay_out_of_its_box():
    rng = np.random.default_rng(6)
    # a sofa (1.2 x 0.5 m, 0.85 m tall) whose masks took part of the rug under it (a third of
    # the points: too few to be the rug) and bled onto the floor in front of it
    seat = np.c_[rng.uniform(-0.6, 0.6, (900, 1)), rng.uniform(-0.1, 0.4, (900, 1)), rng.normal(0.45, 0.005, (900, 1))]
    back = np.c_[rng.uniform(-0.6, 0.6, (600, 1)), rng.normal(0.4, 0.005, (600, 1)), rng.uniform(0.45, 0.85, (600, 1))]
    front = np.c_[rng.uniform(-0.6, 0.6, (500, 1)), rng.normal(-0.1, 0.005, (500, 1)), rng.uniform(0.0, 0.45, (500, 1))]
    sofa = np.c_[np.concatenate([seat, back, front]), np.full(2000, 1.5)].astype(np.float32)
    rug = _rug(rng, n=1000) * np.array([1.0, 1.6, 1.0, 1.0], np.float32)  # 1.4 x 1.6 m round it
    merged = np.concatenate([sofa, rug])
    truth = OrientedBox.from_yaw([0.0, 0.15, 0.425], [1.2, 0.5, 0.85])
    trimmed = object_box(merged, floors=(0.0,))  # default skirt_m 0.05
    whole = object_box(merged, floors=(0.0,), skirt_m=0)
    assert whole.extent[:2].min() > 1.2 and trimmed.extent[:2].min() < 0.7
    assert trimmed.extent[2] > 0.8  # still the sofa's height, down to the floor
    iou = box_iou_matrix([trimmed, whole], [truth])[:, 0]
    assert iou[0] >= 0.6 and iou[1] < 0.4
    # the sofa alone, a table with its legs under its top, and a rug alone: as they were
    table = np.concatenate([_rug(rng, top=0.75, sigma=0.005),
                            np.c_[rng.uniform(-0.6, -0.55, (300, 2)), rng.uniform(0, 0.75, 300), np.full(300, 1.5)]])
    for pts in (sofa, table.astype(np.float32), rug):
        assert np.allclose(object_box(pts, floors=(0.0,)).extent, object_box(pts, floors=(0.0,), skirt_m=0).extent)
    # no storey's floor under it (a wall cabinet seen from below), or no storeys given: as it was
    lifted = merged + np.array([0.0, 0.0, 1.4, 0.0], np.float32)
    assert object_box(lifted, floors=(0.0, 3.0)).extent[:2].min() > 1.2
    assert object_box(merged).extent[:2].min() > 1.2
    with pytest.raises(InputError, match="box_skirt_m"):
        ObjectMapConfig(box_skirt_m=-0.01)


def test_box_settings_are_checked():
    with pytest.raises(InputError, match="merge_box_iou"):
        ObjectMapConfig(merge_box_iou=1.5)
    with pytest.raises(InputError, match="merge_overlap_volume_ratio"):
        ObjectMapConfig(merge_overlap_volume_ratio=-0.1)
    with pytest.raises(InputError, match="box_flat_ratio"):
        ObjectMapConfig(box_flat_ratio=-0.1)
    with pytest.raises(InputError, match="box_base_share"):
        ObjectMapConfig(box_base_share=1.5)
    with pytest.raises(InputError, match="box_range_ratio"):
        ObjectMapConfig(box_range_ratio=0.5)
    with pytest.raises(InputError, match="box_outlier"):
        ObjectMapConfig(box_outlier_std=-1)
    assert ObjectMapConfig(box_range_ratio=0, box_outlier_std=0).box_range_ratio == 0


def _unit(v):
    v = np.asarray(v, np.float32)
    return v / np.linalg.norm(v)


def test_objects_on_the_same_points_merge_unless_their_features_disagree():
    rng = np.random.default_rng(2)
    patch = voxel_downsample(rng.uniform(0, 0.5, (3000, 3)).astype(np.float32), 0.025)
    cushion = _unit([1, 0, 0, 0])
    synonym = _unit([0.45, 0.89, 0, 0])  # cosine 0.45, as "throw pillow" / "cushion"
    unlike = _unit([0.2, 0, 0.98, 0])  # cosine 0.2

    def pair(feat):
        return [_Obj(patch.copy(), cushion, 5, Counter(["cushion"]), Counter([1])),
                _Obj(patch[patch[:, 0] < 0.3].copy(), feat, 3, Counter(["throw pillow"]), Counter([1]))]

    kw = dict(radius=0.025, overlap=0.7, cosine=0.7, voxel_m=0.025)
    assert _post_merge(pair(synonym), **kw)[1] == 0  # ConceptGraphs' 0.7 of both keeps two
    merged, n = _post_merge(pair(synonym), overlap_cosine=0.3, **kw)
    assert n == 1 and merged[0].n_det == 8 and merged[0].captions == Counter({"cushion": 1, "throw pillow": 1})
    assert _post_merge(pair(unlike), overlap_cosine=0.3, **kw)[1] == 0
    # the box merge keeps its own cosine
    apart = [_Obj(patch.copy(), cushion, 5, Counter(), Counter()),
             _Obj(patch.copy() + [0, 0, 0.1], synonym, 3, Counter(), Counter())]
    assert _post_merge(apart, overlap_cosine=0.3, box_overlap=0.5, **{**kw, "overlap": 0.99})[1] == 0


def test_point_overlap_merge_at_the_low_cosine_needs_one_space():
    rng = np.random.default_rng(3)
    bed = rng.uniform([0, 0, 0], [2, 1.5, 0.5], (6000, 3)).astype(np.float32)
    cushion = rng.uniform([0.2, 0.2, 0.5], [0.7, 0.4, 0.9], (800, 3)).astype(np.float32)
    like_bed = _unit([0.54, 0.84, 0, 0])  # cosine 0.54 with the cushion's, as "bed" / "pillow"

    def objs():  # one mask of both once took the cushion's points into the bed
        return [_Obj(voxel_downsample(np.concatenate([bed, cushion]), 0.025), like_bed, 20, Counter(["bed"]), Counter([1])),
                _Obj(voxel_downsample(cushion, 0.025), _unit([1, 0, 0, 0]), 8, Counter(["cushion"]), Counter([2]))]

    kw = dict(radius=0.025, overlap=0.7, cosine=0.7, overlap_cosine=0.3, voxel_m=0.025)
    assert _post_merge(objs(), **kw)[1] == 1  # all the cushion's points lie near the bed's
    kept, n = _post_merge(objs(), overlap_volume_ratio=0.1, **kw)
    assert n == 0 and len(kept) == 2  # its box fills a small share of the bed's
    # two pieces of one cushion under synonyms still merge at the low cosine
    patch = voxel_downsample(cushion, 0.025)

    def pieces():
        return [_Obj(patch.copy(), _unit([1, 0, 0, 0]), 5, Counter(["cushion"]), Counter([2])),
                _Obj(patch[patch[:, 0] < 0.5].copy(), _unit([0.45, 0.89, 0, 0]), 3, Counter(["throw pillow"]),
                     Counter([2]))]

    merged, n = _post_merge(pieces(), overlap_volume_ratio=0.1, **kw)
    assert n == 1 and merged[0].n_det == 8
    # ... at the default share too (a quarter: the piece holds about 60 % of the cushion's box),
    # where the cushion stays apart from the bed
    ratio = ObjectMapConfig().merge_overlap_volume_ratio
    assert _post_merge(pieces(), overlap_volume_ratio=ratio, **kw)[1] == 1
    assert _post_merge(objs(), overlap_volume_ratio=ratio, **kw)[1] == 0
