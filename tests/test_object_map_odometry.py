"""Frame-to-model pose refinement (questmaps.objects.odometry): drift taken out, bad frames passed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from synth_fixtures import two_room_house

from questmaps.config import ObjectMapConfig
from questmaps.errors import InputError
from questmaps.objects.odometry import OdometryStats, refine_poses
from questmaps.synth.render import render_house_frames

CLEAN = dict(width=320, height=240, frames_per_room=12, views_per_object=2, depth_noise_sigma=0.0,
             missing_depth_share=0.0, pose_drift_m=0.0, pose_drift_deg=0.0, threads=1)


@pytest.fixture(scope="module")
def frames():
    return list(render_house_frames(two_room_house(), **CLEAN))


def _drifted(frames, per_frame_m=0.004, per_frame_deg=0.05):
    """The frames with a pose error growing frame by frame (a tracker's drift), first frame exact."""
    out = []
    for k, f in enumerate(frames):
        a = np.deg2rad(per_frame_deg * k)
        err = np.eye(4)
        err[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
        c = f.pose[:3, 3]
        err[:3, 3] = c - err[:3, :3] @ c + [per_frame_m * k, 0.5 * per_frame_m * k, 0.0]
        out.append(dataclasses.replace(f, pose=err @ f.pose))
    return out


def _error(frames, truth):
    return float(np.mean([np.linalg.norm(a.pose[:3, 3] - b.pose[:3, 3]) for a, b in zip(frames, truth)]))


def test_refine_poses_takes_out_frame_drift(frames):
    drifted = _drifted(frames)
    stats = OdometryStats()
    refined = list(refine_poses(drifted, stats=stats, **ObjectMapConfig().odometry_kwargs()))
    assert len(refined) == len(frames) and stats.registered >= len(frames) // 3
    assert _error(refined, frames) < 0.8 * _error(drifted, frames)  # 5.6 -> 4.0 cm
    assert all(np.allclose(r.pose[3], [0, 0, 0, 1]) for r in refined)
    assert np.allclose(refined[0].pose, drifted[0].pose)  # the first frame defines the world


def test_refine_poses_keeps_exact_poses_and_passes_bad_frames(frames):
    bad_pose = dataclasses.replace(frames[3], pose=np.full((4, 4), np.nan))
    no_depth = dataclasses.replace(frames[4], depth_m=np.full_like(frames[4].depth_m, np.nan))
    stream = frames[:3] + [bad_pose, no_depth] + frames[5:]
    stats = OdometryStats()
    refined = list(refine_poses(stream, stats=stats, **ObjectMapConfig().odometry_kwargs()))
    assert stats.passed == 2 and np.isnan(refined[3].pose).all() and refined[4] is no_depth
    assert _error(refined[5:], frames[5:]) < 0.03  # depth-exact frames: ICP adds ~1.5 cm
    assert list(refine_poses([], **ObjectMapConfig().odometry_kwargs())) == []


def test_object_map_config_splits_fusion_and_odometry_keywords():
    cfg = ObjectMapConfig()
    assert "refine_poses" not in cfg.fuse_kwargs() and not any(k.startswith("icp_") for k in cfg.fuse_kwargs())
    assert set(cfg.odometry_kwargs()) == {"voxel_m", "max_correspondence_m", "max_depth_m", "min_fitness",
                                          "max_step_m", "max_step_deg", "structure", "recapture_after"}
    with pytest.raises(InputError, match="icp_recapture_after"):
        ObjectMapConfig(icp_recapture_after=-1)


def _rotation_error_deg(frames, truth):
    return float(np.mean([np.degrees(np.arccos(np.clip((np.trace(a.pose[:3, :3].T @ b.pose[:3, :3]) - 1) / 2, -1, 1)))
                          for a, b in zip(frames, truth)]))


def test_wall_headings_take_out_yaw_drift(frames):
    """Yaw drift alone (0.1 deg a frame, about the camera): lining each frame's walls up with the
    headings seen so far leaves a fraction of the rotation error that ICP alone leaves."""
    kw = ObjectMapConfig().odometry_kwargs()
    drifted = _drifted(frames, per_frame_m=0.0, per_frame_deg=0.1)
    plain = list(refine_poses(drifted, **(kw | {"structure": False})))
    lined_up = list(refine_poses(drifted, **(kw | {"structure": True})))
    assert np.allclose(lined_up[0].pose, drifted[0].pose)
    before, icp_only, ours = (_rotation_error_deg(f, frames) for f in (drifted, plain, lined_up))
    assert ours < 0.5 * icp_only and ours < 0.5 * before


def test_registering_to_the_scan_takes_out_the_drift(frames):
    """With the building's scan as the reference every frame is registered against it: the drift
    cannot accumulate, and even the first frame's error is taken out (frame-to-model ICP keeps it)."""
    from questmaps.synth.scan import scan_house

    scan, _ = scan_house(two_room_house(), rng=np.random.default_rng(0), points_target=300_000, threads=1)
    kw = ObjectMapConfig().odometry_kwargs()
    drifted = _drifted(frames)
    offset = np.eye(4)
    offset[:3, 3] = [0.03, -0.02, 0.0]  # the tracker's world off the scan's by 3.6 cm from the start
    drifted = [dataclasses.replace(f, pose=offset @ f.pose) for f in drifted]
    to_model = list(refine_poses(drifted, **kw))
    stats = OdometryStats()
    to_scan = list(refine_poses(drifted, reference=scan, stats=stats, **kw))
    assert stats.registered >= len(frames) // 2
    assert _error(to_scan, frames) < 0.5 * _error(to_model, frames)
    assert np.linalg.norm(to_scan[0].pose[:3, 3] - frames[0].pose[:3, 3]) < 0.02
    assert ObjectMapConfig().register_to_scan and "register_to_scan" not in ObjectMapConfig().fuse_kwargs()


def test_a_walk_lost_to_the_scan_is_found_again(frames):
    """The tracker's pose jumps 36 cm off a third of the way through (the drift grown over a
    stretch of frames that could not be registered): past the usual passes' 10 cm reach. With the
    wide search after three unregistered frames the walk finds the scan again; without it the
    frames stay about 15 cm off to the end."""
    from questmaps.synth.scan import scan_house

    scan, _ = scan_house(two_room_house(), rng=np.random.default_rng(0), points_target=300_000, threads=1)
    kw = ObjectMapConfig().odometry_kwargs()
    assert kw["recapture_after"] >= 1  # on by default
    jump = np.eye(4)
    jump[:3, 3] = [0.3, 0.2, 0.0]
    k0 = len(frames) // 3
    drifted = frames[:k0] + [dataclasses.replace(f, pose=jump @ f.pose) for f in frames[k0:]]
    stats = OdometryStats()
    found = list(refine_poses(drifted, reference=scan, stats=stats, **kw))
    off = OdometryStats()
    lost = list(refine_poses(drifted, reference=scan, stats=off, **(kw | {"recapture_after": 0})))
    tail = slice(len(frames) - k0, None)
    assert stats.recaptured >= 1 and off.recaptured == 0 and stats.rejected < off.rejected
    assert _error(found[tail], frames[tail]) < 0.02  # 3 mm
    assert _error(lost[tail], frames[tail]) > 0.1  # 15 cm
    assert _error(found[:k0], frames[:k0]) < 0.01  # before the jump: as without the search
    # against the frames' own model (no scan) nothing changes: the model moved with the drift
    plain = list(refine_poses(drifted, **kw))
    assert all(np.allclose(a.pose, b.pose) for a, b in zip(plain, refine_poses(drifted, **(kw | {"recapture_after": 0}))))
