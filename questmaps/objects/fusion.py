"""The 3D object map from posed RGB-D detections, as ConceptGraphs builds it (paper, Method B.1).

Per frame: every ``Detection2D`` (already filtered by mask area, confidence and caption in
``questmaps.objects.detect.detect_frame``) is lifted to world points (``questmaps.objects.lift``: back-project, voxel downsample, largest DBSCAN
cluster). Each detection is then scored against every map object:

- spatial similarity: the share of the detection's points that have an object point within
  ``spatial_radius_m`` (a scipy cKDTree per object; only pairs whose padded bounds overlap are
  searched, which leaves every score unchanged: a pair farther apart scores 0 anyway);
- visual similarity: cosine of the unit features;
- score = (1 + phys_bias) * spatial + (1 - phys_bias) * visual.

A detection whose best score exceeds ``sim_threshold`` merges into that object (points
concatenated and downsampled, feature = detection-count-weighted mean, re-normalised); otherwise it
starts a new object. Scores are computed against the map as it was before the frame, as in
ConceptGraphs. Every ``denoise_interval`` frames each object keeps its largest DBSCAN cluster. At
the end: a last denoise, objects seen fewer than ``min_detections`` times are dropped (unless seen
``min_detections_alone`` times with a box that meets no well-seen object's: ``_keep_seen``), and pairs
whose overlap exceeds ``merge_overlap`` with feature cosine above ``merge_overlap_cosine`` are
merged (ConceptGraphs asks 0.7 of the cosine too; text features of synonyms fall below it; a pair
under ``merge_cosine`` also needs boxes of a size, ``merge_overlap_volume_ratio``), then alike
pairs (``merge_cosine``) whose boxes overlap by ``merge_box_overlap``, and last any pair whose
boxes meet at a 3D IoU above ``merge_box_iou``. Captions are the majority vote of the
detections' captions.

Every point carries the range it was seen from (a fourth column while the map is built; voxel
merging averages it). An object's box comes from its points seen within ``box_range_ratio`` times
its near range, less open3d's statistical outliers (``object_box``): depth noise grows with the
square of the range, and min/max boxes took the far views' smear and a few stray points as size.
A low box whose points spread little in height is a flat surface seen from above (``flat_box``):
its top is their median height.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy.spatial import cKDTree

from questmaps.config import ObjectMapConfig
from questmaps.errors import InputError
from questmaps.io.frames import pose_problem
from questmaps.objects.boxes import (
    OrientedBox,
    box_iou_matrix,
    box_overlap_matrices,
    fit_gravity_box,
)
from questmaps.objects.detections import Detection2D
from questmaps.objects.lift import largest_cluster, lift_mask, voxel_downsample

log = logging.getLogger(__name__)

_D = ObjectMapConfig()
_MIN_DENOISED = 4  # denoising that leaves fewer points keeps the object's points (ConceptGraphs)


class PosedDepth(Protocol):
    """What fusion reads from a frame (``questmaps.io.frames.Frame`` has it).

    depth_m: float32 (H, W) metres, NaN where missing. pose: float64 (4, 4) camera-to-world
    (OpenCV camera, world z up). K: float64 (3, 3) pinhole intrinsics (pixels). id: frame name.
    """

    id: str
    depth_m: np.ndarray
    pose: np.ndarray
    K: np.ndarray


@dataclass(frozen=True)
class FusedObject:
    """One object of the map.

    points: float32 (n, 3) world metres (voxel-downsampled, denoised).
    feature: float32 (D,) unit-norm mean feature of its detections.
    caption: the most frequent caption of its detections ("" if none had one).
    detections: how many detections merged into it.
    centroid: float64 (3,) mean of ``points`` (m).
    box: gravity-aligned oriented box around ``points``.
    sources: histogram {source_id: detections} of the instance ids its masks came from.
    captions: histogram {caption: detections}.
    """

    points: np.ndarray
    feature: np.ndarray
    caption: str
    detections: int
    centroid: np.ndarray
    box: OrientedBox
    sources: dict[int, int]
    captions: dict[str, int]

    @property
    def source_id(self) -> int:
        """The most frequent source id (-1 when none is known)."""
        known = {k: v for k, v in self.sources.items() if k >= 0}
        return max(known, key=known.get) if known else -1


@dataclass(frozen=True)
class ObjectMap:
    """The fused objects and what happened on the way.

    objects: the kept objects, in order of creation.
    dim: feature width D (0 when nothing was detected).
    stats: counters (frames, detections used, detections and frames skipped by reason, objects
        before filtering, merges).
    """

    objects: list[FusedObject]
    dim: int
    stats: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.objects)


@dataclass
class _Obj:
    """A map object while the map is being built (mutable)."""

    points: np.ndarray
    feature: np.ndarray
    n_det: int
    captions: Counter
    sources: Counter
    _tree: cKDTree | None = None
    denoised: bool = False  # unchanged since its last denoise: the next one would change nothing
    xyz: np.ndarray = field(init=False)  # points[:, :3], contiguous
    lo: np.ndarray = field(init=False)
    hi: np.ndarray = field(init=False)
    _box: tuple | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.set_points(self.points)

    def set_points(self, points: np.ndarray) -> None:
        self.points = points  # (n, 4): x, y, z, range it was seen from
        self.xyz = np.ascontiguousarray(points[:, :3])
        self.lo, self.hi = self.xyz.min(axis=0), self.xyz.max(axis=0)
        self._box = None
        self._tree = None
        self.denoised = False

    def box(self, box_kw: dict) -> OrientedBox:
        """``object_box`` of its points (kept until they change)."""
        if self._box is None or self._box[0] != box_kw:
            self._box = (dict(box_kw), object_box(self.points, **box_kw))
        return self._box[1]

    @property
    def tree(self) -> cKDTree:
        if self._tree is None:
            self._tree = cKDTree(self.xyz)
        return self._tree


def _count(stats: dict[str, int], key: str, n: int = 1) -> None:
    stats[key] = stats.get(key, 0) + n


def _frame_problem(frame: PosedDepth) -> str | None:
    pose = np.asarray(frame.pose, np.float64)
    if pose.shape != (4, 4):
        return "bad_pose"
    problem = pose_problem(pose)
    if problem:
        return problem
    K = np.asarray(frame.K, np.float64)
    depth = frame.depth_m
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        return "bad_intrinsics"
    if depth.ndim != 2:
        return "bad_depth"
    h, w = depth.shape
    if not (0 <= K[0, 2] <= w and 0 <= K[1, 2] <= h):
        return "bad_intrinsics"
    if not np.any(depth > 0):
        return "no_depth"
    return None


def _mask_problem(det: Detection2D, shape: tuple[int, int]) -> str | None:
    """The mask filters by area, box and confidence run in ``detect_frame``; this guards the shape."""
    if np.shape(det.mask) != shape:
        return "mask_shape"
    return None


def _unit_feature(det: Detection2D, dim: int | None, where: str) -> np.ndarray | None:
    feat = np.asarray(det.feature, np.float32).reshape(-1)
    if dim is not None and feat.shape[0] != dim:
        raise InputError(f"frame {where}: a detection feature has width {feat.shape[0]}, earlier ones {dim}")
    norm = float(np.linalg.norm(feat))
    if not np.isfinite(norm) or norm < 1e-12:
        return None
    return feat / norm


def _spatial_similarity(det_pts: list[np.ndarray], objs: list[_Obj], radius: float,
                        wanted: np.ndarray | None = None) -> np.ndarray:
    """float64 (M, N): share of detection m's points within ``radius`` of object n's points.

    Only pairs whose bounds, padded by ``radius``, overlap (and that ``wanted`` (M, N) bool, if
    given, asks for) are searched; the others score 0. Of a searched pair only the detection's
    points inside the object's padded bounds are looked up in its tree (the rest cannot be near).
    """
    sim = np.zeros((len(det_pts), len(objs)))
    if not det_pts or not objs:
        return sim
    d_lo = np.stack([p.min(axis=0) for p in det_pts])
    d_hi = np.stack([p.max(axis=0) for p in det_pts])
    o_lo = np.stack([o.lo for o in objs]) - radius
    o_hi = np.stack([o.hi for o in objs]) + radius
    near = np.all((d_lo[:, None] <= o_hi[None]) & (d_hi[:, None] >= o_lo[None]), axis=2)
    if wanted is not None:
        near &= wanted
    for m, n in zip(*np.nonzero(near)):
        pts = det_pts[m]
        inside = pts[np.all((pts >= o_lo[n]) & (pts <= o_hi[n]), axis=1)]
        if len(inside):
            dist, _ = objs[n].tree.query(inside, k=1, distance_upper_bound=radius)
            sim[m, n] = np.count_nonzero(dist < radius) / len(pts)
    return sim


def _merge(into: _Obj, other: _Obj, *, voxel_m: float) -> None:
    """Merge ``other`` into ``into`` (ConceptGraphs ``merge_obj2_into_obj1`` without DBSCAN)."""
    n1, n2 = into.n_det, other.n_det
    feat = into.feature * n1 + other.feature * n2
    into.feature = (feat / max(float(np.linalg.norm(feat)), 1e-12)).astype(np.float32)
    into.n_det = n1 + n2
    into.captions.update(other.captions)
    into.sources.update(other.sources)
    into.set_points(voxel_downsample(np.concatenate([into.points, other.points]), voxel_m))


def _denoise(objs: list[_Obj], *, voxel_m: float, eps: float, min_points: int) -> None:
    for o in objs:
        if len(o.points) <= 1 or o.denoised:
            continue
        kept = largest_cluster(voxel_downsample(o.points, voxel_m), eps=eps, min_points=min_points)
        if len(kept) >= _MIN_DENOISED and len(kept) != len(o.points):
            o.set_points(kept)
        o.denoised = True


def _post_merge(objs: list[_Obj], *, radius: float, overlap: float, cosine: float, voxel_m: float,
                overlap_cosine: float | None = None, box_overlap: float = 0.0, box_iou: float = 0.0,
                overlap_volume_ratio: float = 0.0, box_kw: dict | None = None) -> tuple[list[_Obj], int]:
    """Merge pairs with point overlap > ``overlap`` and feature cosine > ``overlap_cosine``
    (``cosine`` when None), most overlap first.

    overlap[i, j] = share of j's points within ``radius`` of i's (ConceptGraphs'
    ``compute_overlap_matrix_general``); computed once on the map before merging. With
    ``box_overlap`` > 0, a second pass also merges pairs with cosine > ``cosine`` whose gravity
    boxes overlap by more than that share of the smaller box (views of different sides of one
    object share no points). With ``box_iou`` > 0, a last pass merges pairs whose boxes' 3D IoU
    exceeds it whatever their features: two objects do not fill one space, and captions of one
    object disagree ("fridge" / "wardrobe", "light" / "desk lamp") more often than two objects
    meet at such an IoU (a cushion on a sofa or a sink in its vanity fills a small share of the
    larger box). With ``overlap_volume_ratio`` > 0, the first pass merges a pair whose cosine is
    not above ``cosine`` only where the smaller box holds that share of the larger one's volume:
    an object on or in another has all its points near the other's once one mask of both put
    some of them into it, but a box of a few percent of the other's.
    """
    overlap_cosine = cosine if overlap_cosine is None else overlap_cosine
    merges = 0
    if len(objs) > 1 and overlap > 0:  # each pass has its own off switch (0)
        ov = _spatial_similarity([o.xyz for o in objs], objs, radius).T  # [i, j]: j's points near i
        if overlap_volume_ratio > 0 and overlap_cosine < cosine:
            # a pair alike only at the lower cosine must also fill one space (an object on another
            # shares its points with it once one mask took in both, but not its box)
            feats = np.stack([o.feature for o in objs])
            unlike = (feats @ feats.T) <= cosine
            cand = (ov > overlap) & unlike
            if cand.any():
                vol = np.array([o.box(box_kw or {}).volume for o in objs])
                ratio = np.minimum(vol[:, None], vol[None, :]) / np.maximum(np.maximum(vol[:, None], vol[None, :]), 1e-12)
                ov = np.where(cand & (ratio < overlap_volume_ratio), 0.0, ov)
        objs, merges = _merge_pairs(objs, ov, overlap=overlap, cosine=overlap_cosine, voxel_m=voxel_m)
    if box_overlap > 0 and len(objs) > 1:
        boxes = [o.box(box_kw or {}) for o in objs]
        inter, vol, _ = box_overlap_matrices(boxes, boxes)
        share = inter / np.maximum(np.minimum(vol[:, None], vol[None, :]), 1e-12)
        objs, more = _merge_pairs(objs, share, overlap=box_overlap, cosine=cosine, voxel_m=voxel_m)
        merges += more
    if box_iou > 0 and len(objs) > 1:
        boxes = [o.box(box_kw or {}) for o in objs]
        objs, more = _merge_pairs(objs, box_iou_matrix(boxes, boxes), overlap=box_iou, cosine=-np.inf,
                                  voxel_m=voxel_m)
        merges += more
    return objs, merges


def _merge_pairs(objs: list[_Obj], score: np.ndarray, *, overlap: float, cosine: float,
                 voxel_m: float) -> tuple[list[_Obj], int]:
    """One greedy pass: pairs (i, j) with score > ``overlap`` and cosine > ``cosine``, best first,
    i merged into j while both are still kept."""
    score = score.copy()
    np.fill_diagonal(score, 0.0)
    feats = np.stack([o.feature for o in objs])
    cos = feats @ feats.T
    ii, jj = np.nonzero((score > overlap) & (cos > cosine))
    order = np.argsort(-score[ii, jj], kind="stable")
    kept = np.ones(len(objs), bool)
    merges = 0
    for i, j in zip(ii[order], jj[order]):
        if kept[i] and kept[j]:
            _merge(objs[j], objs[i], voxel_m=voxel_m)
            kept[i] = False
            merges += 1
    return [o for o, k in zip(objs, kept) if k], merges


_NEAR_RANGE_Q = 0.05  # an object's near range: this quantile of its points' ranges
_MIN_BOX_POINTS = 8  # fewer points left by a filter: the box keeps the points before it


def object_box(points: np.ndarray, *, range_ratio: float = _D.box_range_ratio,
               flat_ratio: float = _D.box_flat_ratio,
               base_share: float = _D.box_base_share,
               outlier_std: float = _D.box_outlier_std,
               outlier_neighbors: int = _D.box_outlier_neighbors,
               skirt_m: float = _D.box_skirt_m,
               floors: Sequence[float] = ()) -> OrientedBox:
    """The gravity box of an object's points (float (n, 4): x, y, z, range seen from, m; (n, 3)
    points have no ranges, and the range filter is skipped).

    Only the points seen from within ``range_ratio`` times the object's near range shape it
    (depth noise grows with range squared), then open3d's statistical outlier removal drops
    stray points (``outlier_std`` standard deviations over ``outlier_neighbors`` neighbours);
    0 turns either off. A filter that would leave under 8 points is skipped. Then a flat floor
    object with something standing on it keeps only its own layer (:func:`base_layer`,
    ``base_share``; only where its underside is on one of ``floors``, the storeys' floor heights:
    none given, none looked for), a taller one standing on a floor loses the points of its
    bottom layer that reach out past the rest of it (:func:`trim_skirt`, ``skirt_m``), and a flat
    object's height comes from the bulk of its points (:func:`flat_box`, ``flat_ratio``).
    """
    pts = np.asarray(points[:, :3], np.float64)
    if range_ratio > 0 and points.shape[1] > 3 and len(pts) >= _MIN_BOX_POINTS:
        rng_m = points[:, 3]
        keep = rng_m <= range_ratio * np.quantile(rng_m, _NEAR_RANGE_Q)
        if keep.sum() >= _MIN_BOX_POINTS:
            pts = pts[keep]
    if outlier_std > 0 and len(pts) > max(outlier_neighbors, _MIN_BOX_POINTS):
        import open3d as o3d

        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        _, idx = cloud.remove_statistical_outlier(nb_neighbors=int(outlier_neighbors), std_ratio=float(outlier_std))
        if len(idx) >= _MIN_BOX_POINTS:
            pts = pts[np.asarray(idx)]
    if base_share > 0 and len(floors) and len(pts) >= _MIN_BOX_POINTS:
        pts = base_layer(pts, share=base_share, floors=floors)
    if skirt_m > 0 and len(floors) and len(pts) >= _MIN_BOX_POINTS:
        pts = trim_skirt(pts, margin_m=skirt_m, floors=floors)
    box = fit_gravity_box(pts)
    if flat_ratio > 0 and len(pts) >= _MIN_BOX_POINTS:
        box = flat_box(box, pts, ratio=flat_ratio)
    return box


_FLAT_Q = 0.1  # a flat object's central height spread: between these quantiles of its points
_FLAT_LOW_Q = 0.02  # a flat object's underside: this quantile of its points' heights
_FLAT_MAX_M = 0.15  # only a box at most this tall can be a flat horizontal object (a bathtub seen from
# above, 19 cm, is not)


_BASE_LAYER_M = 0.04  # a flat floor object's layer: this far above its points' underside
_ON_FLOOR_M = 0.05  # ... whose underside is this close to a storey's floor
_SKIRT_M = 0.1  # an object's bottom layer, whose points must lie under the rest of it


def base_layer(pts: np.ndarray, *, share: float, floors: Sequence[float]) -> np.ndarray:
    """``pts`` (float (n, 3)), or only its bottom layer where that layer is most of it.

    A rug and the sofa or bed standing on it are often one mask (an image segmenter merges
    neighbours), so their points make one object: mostly a layer a few centimetres thick on the
    floor, with the furniture's above it. Its box took the furniture's height and met neither
    object (a rug under a sofa at 3D IoU 0.01). Where at least ``share`` of the points lie within
    4 cm of their underside (2nd percentile) and the points reach higher than 15 cm, the object
    is that layer. Furniture standing on the floor shows its sides and top, not such a layer;
    the layer must lie on a floor (its underside within 5 cm of one of ``floors``): the underside
    of a wall cabinet seen from below, the counter under a microwave merged with it or the floor
    of a bathtub are layers of this kind that lie on none.
    """
    z = pts[:, 2]
    lo = float(np.quantile(z, _FLAT_LOW_Q))
    if float(z.max()) - lo <= _FLAT_MAX_M or not any(abs(lo - f) <= _ON_FLOOR_M for f in floors):
        return pts
    low = z < lo + _BASE_LAYER_M
    if low.sum() < _MIN_BOX_POINTS or low.mean() < share:
        return pts
    return pts[low]


def trim_skirt(pts: np.ndarray, *, margin_m: float, floors: Sequence[float]) -> np.ndarray:
    """``pts`` (float (n, 3)) without the points of its bottom layer that lie outside the
    footprint of the rest of it.

    Furniture is no wider at the floor than above it (a sofa's base and legs stand under its
    seat and back), but its masks bleed onto the floor round it, and a rug it stands on joins it
    where a segmenter merges the two: those points lie in a layer a few centimetres thick on the
    floor and reach out past the furniture, and the box took them (a sofa's 0.85 m depth became
    1.95 m). For an object reaching higher than 15 cm whose underside (2nd percentile) is on one
    of ``floors``, the points within 10 cm of that underside (a rug's, with the depth noise of a
    floor filmed at a grazing angle) are kept only inside the gravity box of the points above
    them, grown by ``margin_m``.
    """
    z = pts[:, 2]
    lo = float(np.quantile(z, _FLAT_LOW_Q))
    if float(z.max()) - lo <= _FLAT_MAX_M or not any(abs(lo - f) <= _ON_FLOOR_M for f in floors):
        return pts
    low = z < lo + _SKIRT_M
    if (~low).sum() < _MIN_BOX_POINTS or not low.any():
        return pts
    above = fit_gravity_box(pts[~low])
    rel = (pts[low, :2] - above.center[:2]) @ above.axes[:2, :2]
    inside = np.all(np.abs(rel) <= above.extent[:2] / 2 + margin_m, axis=1)
    keep = ~low
    keep[np.flatnonzero(low)[inside]] = True
    return pts[keep] if keep.sum() >= _MIN_BOX_POINTS else pts


def flat_box(box: OrientedBox, pts: np.ndarray, *, ratio: float) -> OrientedBox:
    """``box`` with a flat horizontal object's height range taken from the bulk of its points.

    A rug is seen from above as one surface; its points scatter above and below it by the depth
    noise (a few centimetres at the grazing angles a floor is filmed at), and the feet of
    furniture standing on it add points above. Where a box is at most 15 cm tall and the points'
    central height spread (10th to 90th percentile) is under ``ratio`` times its short side, the
    object is such a surface: its top is the points' median height (the surface seen) and it
    reaches down to their 2nd percentile, instead of the points' extremes.
    """
    if box.extent[2] > _FLAT_MAX_M:
        return box
    z = pts[:, 2]
    q10, q90 = np.quantile(z, [_FLAT_Q, 1 - _FLAT_Q])
    if not q90 - q10 < ratio * box.extent[1]:
        return box
    lo, hi = np.quantile(z, [_FLAT_LOW_Q, 0.5])
    extent = box.extent.copy()
    extent[2] = max(float(hi - lo), 1e-3)
    centre = box.center.copy()
    centre[2] = (lo + hi) / 2
    return OrientedBox(center=centre, axes=box.axes, extent=extent)


def _majority(counter: Counter) -> str:
    named = Counter({k: v for k, v in counter.items() if k})
    return named.most_common(1)[0][0] if named else ""


def _finish(o: _Obj, box_kw: dict) -> FusedObject:
    pts = o.xyz.astype(np.float32, copy=False)
    return FusedObject(
        points=pts,
        feature=o.feature.astype(np.float32),
        caption=_majority(o.captions),
        detections=int(o.n_det),
        centroid=pts.mean(axis=0).astype(np.float64),
        box=o.box(box_kw),
        sources={int(k): int(v) for k, v in o.sources.items()},
        captions={str(k): int(v) for k, v in o.captions.items()},
    )


def fuse(
    detections_per_frame: Iterable[tuple[PosedDepth, Sequence[Detection2D]]],
    *,
    max_depth_m: float | None = _D.max_depth_m,
    voxel_m: float = _D.voxel_m,
    dbscan_eps: float = _D.dbscan_eps,
    dbscan_min_points: int = _D.dbscan_min_points,
    min_points: int = _D.min_points,
    spatial_radius_m: float = _D.spatial_radius_m,
    phys_bias: float = _D.phys_bias,
    sim_threshold: float = _D.sim_threshold,
    denoise_interval: int = _D.denoise_interval,
    min_detections: int = _D.min_detections,
    min_detections_alone: int = _D.min_detections_alone,
    min_object_points: int = _D.min_object_points,
    merge_overlap: float = _D.merge_overlap,
    merge_cosine: float = _D.merge_cosine,
    merge_overlap_cosine: float = _D.merge_overlap_cosine,
    merge_box_overlap: float = _D.merge_box_overlap,
    merge_box_iou: float = _D.merge_box_iou,
    merge_overlap_volume_ratio: float = _D.merge_overlap_volume_ratio,
    box_range_ratio: float = _D.box_range_ratio,
    box_flat_ratio: float = _D.box_flat_ratio,
    box_base_share: float = _D.box_base_share,
    box_outlier_std: float = _D.box_outlier_std,
    box_outlier_neighbors: int = _D.box_outlier_neighbors,
    box_skirt_m: float = _D.box_skirt_m,
    floors: Sequence[float] = (),
    on_frame: Callable[[int], None] | None = None,
) -> ObjectMap:
    """Fuse per-frame 2D detections into 3D objects (see the module docstring; defaults: ConceptGraphs').

    detections_per_frame: (frame, detections) pairs in capture order; a frame needs ``depth_m``,
        ``pose``, ``K`` and ``id`` (``PosedDepth``); masks must be on the depth grid.
    on_frame: called with the number of frames seen so far after each frame (a progress bar).
    floors: the storeys' floor heights (m, world z), where known: a flat floor object's layer is
        looked for only on a floor (``object_box``'s ``floors``).
    Frames with a NaN / non-rigid pose, bad intrinsics or no depth, and detections failing a filter,
    are skipped and counted in ``stats`` (a warning sums the skips up). Features of different
    widths raise ``InputError``.
    """
    stats: dict[str, int] = {"frames": 0, "frames_used": 0, "detections": 0, "detections_used": 0}
    objs: list[_Obj] = []
    dim: int | None = None
    for frame, dets in detections_per_frame:
        stats["frames"] += 1
        problem = _frame_problem(frame)
        dets = list(dets)
        stats["detections"] += len(dets)
        if problem:
            _count(stats, f"frame_skipped_{problem}")
            _count(stats, "detection_skipped_frame", len(dets))
        else:
            stats["frames_used"] += 1
            new: list[_Obj] = []
            for det in dets:
                why = _mask_problem(det, frame.depth_m.shape)
                feat = None if why else _unit_feature(det, dim, frame.id)
                if why is None and feat is None:
                    why = "bad_feature"
                if why is None:
                    pts = lift_mask(frame.depth_m, det.mask, frame.K, frame.pose, voxel_m=voxel_m,
                                    dbscan_eps=dbscan_eps, dbscan_min_points=dbscan_min_points,
                                    max_depth_m=max_depth_m)
                    if len(pts) < max(min_points, 1):
                        why = "few_points"
                    else:  # each point keeps the range it was seen from (its depth noise grows with it)
                        rng_m = np.linalg.norm(pts - np.asarray(frame.pose, np.float32)[:3, 3], axis=1)
                        pts = np.concatenate([pts, rng_m[:, None]], axis=1)
                if why:
                    _count(stats, f"detection_skipped_{why}")
                    continue
                dim = feat.shape[0]
                new.append(_Obj(pts, feat, 1, Counter([det.caption]), Counter([int(det.source_id)])))
            stats["detections_used"] += len(new)
            _associate(objs, new, radius=spatial_radius_m, phys_bias=phys_bias,
                       sim_threshold=sim_threshold, voxel_m=voxel_m, stats=stats)
        if denoise_interval > 0 and stats["frames"] % denoise_interval == 0:
            _denoise(objs, voxel_m=voxel_m, eps=dbscan_eps, min_points=dbscan_min_points)
        if on_frame is not None:
            on_frame(stats["frames"])

    _denoise(objs, voxel_m=voxel_m, eps=dbscan_eps, min_points=dbscan_min_points)
    box_kw = {"range_ratio": box_range_ratio, "flat_ratio": box_flat_ratio, "base_share": box_base_share, "floors": tuple(float(z) for z in floors), "outlier_std": box_outlier_std, "outlier_neighbors": box_outlier_neighbors, "skirt_m": box_skirt_m}
    stats["objects_before_filter"] = len(objs)
    objs, stats["kept_alone"] = _keep_seen(objs, min_detections=min_detections, alone=min_detections_alone,
                                           min_points=min_object_points, box_kw=box_kw)
    objs, merges = _post_merge(objs, radius=spatial_radius_m, overlap=merge_overlap,
                               cosine=merge_cosine, overlap_cosine=merge_overlap_cosine, voxel_m=voxel_m,
                               box_overlap=merge_box_overlap, box_iou=merge_box_iou,
                               overlap_volume_ratio=merge_overlap_volume_ratio, box_kw=box_kw)
    stats["post_merges"] = merges
    stats["objects"] = len(objs)
    skipped = {k: v for k, v in stats.items() if "skipped" in k and v}
    if skipped:
        log.warning("object map: skipped %s", ", ".join(f"{v} {k}" for k, v in sorted(skipped.items())))
    return ObjectMap(objects=[_finish(o, box_kw) for o in objs], dim=dim or 0, stats=stats)


def _keep_seen(objs: list[_Obj], *, min_detections: int, alone: int, min_points: int,
               box_kw: dict) -> tuple[list[_Obj], int]:
    """(the objects the final filter keeps, in map order; how many of them were kept alone).

    An object with at least ``min_points`` points is kept when seen ``min_detections`` times, or
    ``alone`` times (fewer than ``min_detections``; 0: never) where its box meets the box of no
    object seen ``min_detections`` times. A rarely seen object beside a well-seen one is mostly
    a piece of it (a view of its side that did not join) or a duplicate; one standing alone (a
    picture in two frames of a walk) is the only view of what is there.
    """
    full = [o for o in objs if len(o.points) >= min_points]
    keep = [o.n_det >= min_detections for o in full]
    rare = [i for i, o in enumerate(full) if 0 < alone <= o.n_det < min_detections]
    if rare:
        seen = [o.box(box_kw) for o, k in zip(full, keep) if k]
        inter, _, _ = box_overlap_matrices([full[i].box(box_kw) for i in rare], seen)
        for i, meets in zip(rare, inter.max(axis=1, initial=0.0) > 0):
            keep[i] = not meets
    kept = [o for o, k in zip(full, keep) if k]
    return kept, len(kept) - sum(o.n_det >= min_detections for o in full)


def _associate(objs: list[_Obj], new: list[_Obj], *, radius: float, phys_bias: float,
               sim_threshold: float, voxel_m: float, stats: dict[str, int]) -> None:
    """Merge each new detection into its best-scoring map object, or add it (in place)."""
    if not new:
        return
    if not objs:
        objs.extend(new)
        _count(stats, "new_objects", len(new))
        return
    visual = np.stack([d.feature for d in new]) @ np.stack([o.feature for o in objs]).T
    # a pair that cannot pass the threshold even with full overlap never decides anything (the
    # best pair either passes, and outscores it, or the detection starts an object): not searched
    reachable = (1 + phys_bias) + (1 - phys_bias) * visual > sim_threshold
    spatial = _spatial_similarity([d.xyz for d in new], objs, radius, wanted=reachable)
    score = (1 + phys_bias) * spatial + (1 - phys_bias) * visual
    best = score.argmax(axis=1)
    ok = score[np.arange(len(new)), best] > sim_threshold
    targets = list(objs)  # the map before this frame
    for det, b, merge in zip(new, best, ok):
        if merge:
            _merge(targets[b], det, voxel_m=voxel_m)
            _count(stats, "merged_detections")
        else:
            objs.append(det)
            _count(stats, "new_objects")
