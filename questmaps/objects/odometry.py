"""Frame-to-model pose refinement of posed RGB-D frames (open3d point-to-plane ICP).

A tracker's poses drift: by the end of a walk the views of one object no longer line up. Real
scanning pipelines (KinectFusion, BundleFusion, ConceptGraphs' own SLAM front ends) register each
frame against the surface fused so far. ``refine_poses`` does that before masks are lifted: each
frame's depth, back-projected and voxel-downsampled, is registered by open3d's point-to-plane ICP
(``o3d.pipelines.registration.registration_icp``) against the model points near it, starting from
the reported pose with the correction found so far. Of the step only the directions the frame's
surfaces pin down are kept (ICP slides along a lone wall), and half of it is taken (registration
errors are random and cancel, drift is not); the refined frame's points then join the model. A
registration that explains too little of the frame (``min_fitness``) or moves the pose more than a
tracker's drift could (``max_step_m``, ``max_step_deg``) is not taken: the frame keeps the
correction of the frame before and stays out of the model. The first frame defines the world, as
the tracker's does.

Registered against a building's scan (``reference``), a frame that cannot be registered leaves
its pose to the tracker, whose drift keeps growing; the step allowed grows with each such frame,
but the usual passes reach only 10 cm. On a long walk (an office floor's 1,500 frames) the drift
outgrew that reach while a run of frames could not be registered, and from then on none could:
poses 30-60 cm off for 200 frames. So once ``recapture_after`` frames in a row were not
registered, a frame the usual passes cannot register is searched again from as far as the step
allowed reaches (correspondence distances halving from there, each with a robust kernel as wide),
and what is found there is taken whole.

Before ICP, the frame's heading is first set against the building itself (``structure``; the
idea of Manhattan-world and structure-aware odometry, without assuming right angles). Yaw drift is
what ICP against an already drifted model cannot take out, and a degree of it moves a surface
3.5 cm at 2 m. But walls keep their directions: the headings of the frame's wall normals (within
10 deg of horizontal; a histogram modulo 180 deg, so a wall seen from either side counts alike)
are matched against the histogram of every wall heading seen so far, from the first frame on,
and the yaw within +-4 deg that lines them up best is taken. Only the building's own directions
are used, so walls at any angles work; a frame that shows too few wall normals, or walls mostly in
directions not seen before (their headings then join the reference), keeps its yaw.
The turn is found again for every frame: an error in one does not carry into the next. (Tilt
was tried the same way from floor normals and made poses worse: normals of noisy depth seen at
a grazing angle lean toward the camera.)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from questmaps.io.frames import Frame, pose_problem
from questmaps.o3d import o3d

_MIN_POINTS = 200  # a frame or model crop with fewer points is not registered
_MAX_REFERENCE_POINTS = 4_000_000  # a larger scan is strided first (then voxelised anyway)
_MAX_BUDGET = 4  # registering to a scan: the step allowed grows to 5x after unregistered frames
_CROP_PAD_M = 0.3  # model points this far beyond the frame's bounds are kept for ICP
_STRIDE = 4  # every this many pixels' depth (each way) is registered
_DAMPING = 0.5  # share of each registration's step taken: random errors cancel, drift does not
_MIN_EIGEN = 0.03  # step directions the frame's surfaces constrain less (normalised) are dropped
_WALL_SIN = np.sin(np.radians(10.0))  # normals this close to horizontal are walls
_MIN_NORMALS = 40  # a frame with fewer wall normals keeps its yaw
_YAW_BIN_DEG = 0.5
_MAX_YAW_DEG = 4.0
_YAW_SIGMA_DEG = 1.0  # smoothing of the wall-direction histogram
_MIN_SUPPORT = 0.3  # share of a frame's wall normals on known directions for its yaw to be set


@dataclass
class OdometryStats:
    """What ``refine_poses`` did: frames registered, rejected (no fit, or new ground: the
    correction so far), passed (bad pose or too little depth); recaptured: of the registered, those
    found by the wide search after frames that could not be registered (``recapture_after``)."""

    registered: int = 0
    rejected: int = 0
    passed: int = 0
    recaptured: int = 0


def _camera_points(frame: Frame, *, stride: int, max_depth_m: float) -> np.ndarray:
    """float64 (N, 3) camera-frame points of every ``stride``-th pixel with depth in range."""
    d = frame.depth_m[::stride, ::stride].astype(np.float64)
    v, u = np.nonzero(np.isfinite(d) & (d > 0) & (d < max_depth_m))
    z = d[v, u]
    K = frame.K
    u, v = u * stride, v * stride
    return np.c_[(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z]


def _rotation_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def _register(src, model, pose: np.ndarray, passes: list, *, pad_m: float, max_correspondence_m: float,
              min_fitness: float, max_step_m: float, max_step_deg: float,
              damping: float = _DAMPING) -> tuple[np.ndarray, bool] | None:
    """(the pose ICP's ``passes`` (distance, estimation) find for ``src`` against ``model`` from
    ``pose``, kept along the well-posed directions and ``damping`` of it taken; whether it may be
    taken: enough fitness, a step within ``max_step_m`` / ``max_step_deg``), or None where the
    model near the frame (its bounds grown by ``pad_m``) or the frame has too few points."""
    reg = o3d.pipelines.registration
    world = np.asarray(src.points) @ pose[:3, :3].T + pose[:3, 3]
    target = model.crop(o3d.geometry.AxisAlignedBoundingBox(world.min(0) - pad_m, world.max(0) + pad_m))
    if len(target.points) < _MIN_POINTS or len(src.points) < _MIN_POINTS:
        return None
    est = pose
    for dist, estimation in passes:
        est = reg.registration_icp(src, target, dist, est, estimation,
                                   reg.ICPConvergenceCriteria(max_iteration=20)).transformation
    est = _well_posed_step(src, target, pose, est, max_correspondence_m, damping) @ pose
    after = reg.evaluate_registration(src, target, max_correspondence_m, est)
    step = est @ np.linalg.inv(pose)
    taken = (after.fitness >= min_fitness and np.linalg.norm(step[:3, 3]) <= max_step_m
             and _rotation_deg(step[:3, :3]) <= max_step_deg)
    return est, bool(taken)


def _coarse_passes(reach_m: float, max_correspondence_m: float) -> list[tuple[float, object]]:
    """ICP passes (correspondence distance, estimation) from ``reach_m`` down to just above the
    usual coarse pass (twice ``max_correspondence_m``), halving; each pass's robust kernel as
    wide as its distance (a kernel of the fine pass's width would ignore the residuals of a
    pose that far off)."""
    reg = o3d.pipelines.registration
    out, dist = [], float(reach_m)
    while dist > 2.0 * max_correspondence_m * 1.001:
        out.append((dist, reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=dist))))
        dist /= 2.0
    return out


def _well_posed_step(src, target, pose: np.ndarray, est: np.ndarray, dist: float,
                     damping: float) -> np.ndarray:
    """float64 (4, 4) the world-frame step ``est @ inv(pose)`` kept only along the directions the
    frame's surfaces pin down.

    Point-to-plane ICP slides freely along a lone wall or floor (depth noise moves it there):
    the step, as a twist about the frame's centroid, is projected onto the eigenvectors of the
    normalised point-to-plane normal matrix (rows [(q - c) x n, n] of the correspondences) whose
    eigenvalues reach ``_MIN_EIGEN`` (as LOAM's degeneracy handling).
    """
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    q = np.asarray(src.points) @ est[:3, :3].T + est[:3, 3]
    d, idx = cKDTree(np.asarray(target.points)).query(q, distance_upper_bound=dist)
    ok = np.isfinite(d)
    step = est @ np.linalg.inv(pose)
    if ok.sum() < 6:
        return np.eye(4)
    c = q[ok].mean(0)
    n = np.asarray(target.normals)[idx[ok]]
    J = np.c_[np.cross(q[ok] - c, n), n]
    lam, vec = np.linalg.eigh(J.T @ J / ok.sum())
    R = step[:3, :3]
    xi = np.r_[Rotation.from_matrix(R).as_rotvec(), R @ c + step[:3, 3] - c]
    keep = vec[:, lam >= _MIN_EIGEN]
    xi = damping * (keep @ (keep.T @ xi))
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(xi[:3]).as_matrix()
    out[:3, 3] = c + xi[3:] - out[:3, :3] @ c
    return out


def _heading_histogram(normals: np.ndarray) -> np.ndarray | None:
    """float64 (180 / _YAW_BIN_DEG,) counts of the wall normals' headings modulo 180 deg (None when
    under ``_MIN_NORMALS`` walls)."""
    wall = normals[np.abs(normals[:, 2]) < _WALL_SIN]
    if len(wall) < _MIN_NORMALS:
        return None
    heading = np.degrees(np.arctan2(wall[:, 1], wall[:, 0])) % 180.0
    bins = int(round(180.0 / _YAW_BIN_DEG))
    return np.bincount((heading / _YAW_BIN_DEG).astype(np.int64) % bins, minlength=bins).astype(np.float64)


def _smooth_circular(hist: np.ndarray) -> np.ndarray:
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(hist, _YAW_SIGMA_DEG / _YAW_BIN_DEG, mode="wrap")


def _yaw_offset_deg(hist: np.ndarray, reference: np.ndarray) -> float | None:
    """The yaw (deg, within +-``_MAX_YAW_DEG``) turning the frame's ``hist`` onto the smoothed
    ``reference`` best (parabolic refinement between bins); None when the frame's walls are not
    the reference's: under ``_MIN_SUPPORT`` of them on its directions, or the best turn at the
    edge of the window (the tail of another direction, not a match)."""
    steps = int(round(_MAX_YAW_DEG / _YAW_BIN_DEG))
    shifts = np.arange(-steps, steps + 1)
    weight = reference / max(float(reference.max()), 1e-12)
    score = np.array([hist @ np.roll(weight, -k) for k in shifts])
    b = int(np.argmax(score))
    if b in (0, len(score) - 1) or score[b] < _MIN_SUPPORT * hist.sum():
        return None
    den = score[b - 1] - 2 * score[b] + score[b + 1]
    frac = 0.5 * (score[b - 1] - score[b + 1]) / den if den < 0 else 0.0
    return float((shifts[b] + frac) * _YAW_BIN_DEG)


def _rot_z(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class _Structure:
    """The wall headings of the frames so far (world, from the first frame on), and the yaw that
    sets a frame against them."""

    def __init__(self) -> None:
        self.reference: np.ndarray | None = None

    def correct(self, pose: np.ndarray, cam_normals: np.ndarray, *, first: bool = False) -> np.ndarray:
        """``pose`` turned about world z through the camera centre so that its walls line up with
        the headings seen so far (``first``: left as it is); its headings then join them."""
        R = pose[:3, :3]
        normals = cam_normals @ R.T
        hist = _heading_histogram(normals)
        if hist is None:
            return pose
        out = pose
        if self.reference is not None and not first:
            yaw = _yaw_offset_deg(hist, _smooth_circular(self.reference))
            if yaw is not None:
                out = pose.copy()
                out[:3, :3] = _rot_z(yaw) @ R
                hist = _heading_histogram(normals @ _rot_z(yaw).T)
        self.reference = hist if self.reference is None else self.reference + hist
        return out


def refine_poses(
    frames: Iterable[Frame],
    *,
    voxel_m: float,
    max_correspondence_m: float,
    max_depth_m: float,
    min_fitness: float,
    max_step_m: float,
    max_step_deg: float,
    structure: bool = True,
    reference: np.ndarray | None = None,
    recapture_after: int = 3,
    stats: OdometryStats | None = None,
) -> Iterator[Frame]:
    """The frames again, each with its pose refined against the model fused from those before.

    voxel_m: model and frame downsampling (m). max_correspondence_m: ICP's inlier distance (a
    coarse pass at twice it first). max_depth_m: farther depth is left out (its noise grows with
    depth squared). min_fitness: least share of the frame's points with a model point within
    ``max_correspondence_m`` for the registration to be taken. max_step_m, max_step_deg: largest
    change of the pose it may make over the reported pose with the correction so far.
    structure: first turn each frame's heading onto the wall directions seen so far (the module
    docstring).
    reference: float (N, 3) world points of the building already registered (the scene folder's
        scan): every frame is registered against it instead of against the frames before, so
        drift cannot accumulate (the model stays the reference; ``structure`` is not needed).
    recapture_after: registering to ``reference``, once this many frames in a row were not
        registered, a frame the usual passes cannot register is searched again from as far as
        the step allowed reaches, correspondence distances halving down to the usual coarse pass,
        and what that finds is taken whole (0: off). On a long walk the tracker's drift outgrew
        the usual 10 cm reach while frames could not be registered, and then no later frame
        could be until the walk happened to drift back. Not after a single frame: one that fits
        nothing (clutter, a view past the depth limit) leaves a good pose, and searching from it
        took alignments 6-18 cm off for 8 of 15 catches on an office floor.
    Frames with a bad pose or too little depth pass unchanged (counted in ``stats``).
    """
    stats = stats if stats is not None else OdometryStats()
    reg = o3d.pipelines.registration
    point_to_plane = reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=max_correspondence_m))
    normals = o3d.geometry.KDTreeSearchParamHybrid(radius=3.0 * voxel_m, max_nn=20)
    correction = np.eye(4)  # world <- the tracker's world, as far as found
    model: o3d.geometry.PointCloud | None = None
    fixed = reference is not None and len(reference) >= _MIN_POINTS
    if fixed:
        ref = np.asarray(reference)
        if len(ref) > _MAX_REFERENCE_POINTS:  # bounded memory (open3d copies to float64)
            ref = ref[:: int(np.ceil(len(ref) / _MAX_REFERENCE_POINTS))]
        model = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(ref, np.float64)))
        model = model.voxel_down_sample(voxel_m)
        model.estimate_normals(normals)
        structure = False
    shape = _Structure()
    since = 0  # frames since the last registered one
    recapture = fixed and recapture_after > 0
    usual = [(2.0 * max_correspondence_m, point_to_plane), (max_correspondence_m, point_to_plane)]
    for frame in frames:
        cam = _camera_points(frame, stride=_STRIDE, max_depth_m=max_depth_m)
        if pose_problem(frame.pose) is not None or len(cam) < _MIN_POINTS:
            stats.passed += 1
            yield frame
            continue
        src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cam)).voxel_down_sample(voxel_m)
        src.estimate_normals(normals)
        src.orient_normals_towards_camera_location(np.zeros(3))
        pose = correction @ frame.pose
        if structure:
            pose = shape.correct(pose, np.asarray(src.normals), first=model is None)
        if model is not None:
            # Against the scan the drift since the last registered frame must be allowed for:
            # it grows with each frame that could not be registered (against the frames' own
            # model it does not, since the model drifted with them).
            budget = 1.0 + min(since, _MAX_BUDGET) if fixed else 1.0
            found = _register(src, model, pose, usual, pad_m=_CROP_PAD_M, max_correspondence_m=max_correspondence_m,
                              min_fitness=min_fitness, max_step_m=budget * max_step_m,
                              max_step_deg=budget * max_step_deg)
            if found is None:
                stats.rejected += 1
            else:
                est, taken = found
                reach = budget * max_step_m / _DAMPING  # the most the usual passes' undamped fit may move
                coarse = (_coarse_passes(reach, max_correspondence_m)
                          if not taken and recapture and since >= recapture_after else [])
                if coarse:
                    # Lost for a while: search as far as the pose may have drifted by now, and take
                    # the whole of what is found (a pose found again is not one of the small random
                    # errors that damping averages out; half of it would fit too little to be taken).
                    again = _register(src, model, pose, coarse + usual, pad_m=max(_CROP_PAD_M, reach),
                                      max_correspondence_m=max_correspondence_m, min_fitness=min_fitness,
                                      max_step_m=reach, max_step_deg=budget * max_step_deg / _DAMPING,
                                      damping=1.0)
                    if again is not None and again[1]:
                        est, taken = again
                        stats.recaptured += 1
                since = 0 if taken else since + 1
                if taken:
                    pose = est
                    correction = pose @ np.linalg.inv(frame.pose)
                    stats.registered += 1
                else:
                    stats.rejected += 1
                    yield dataclasses.replace(frame, pose=pose)
                    continue  # a frame that does not fit stays out of the model
        else:
            stats.registered += 1
        if not fixed:
            src.transform(pose)
            model = src if model is None else (model + src).voxel_down_sample(voxel_m)
        yield dataclasses.replace(frame, pose=pose)
