"""The frames/ format: round trip, validation, counted skips, one-line errors."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
from PIL import Image

from questmaps.errors import InputError
from questmaps.io.frames import (
    Frame,
    FrameStats,
    depth_to_png,
    has_frames,
    intrinsics_matrix,
    iter_frames,
    read_frames_index,
    write_frames,
)

W, H = 16, 12
K = intrinsics_matrix(20.0, 20.0, W / 2, H / 2)


def _pose(yaw: float = 0.0, t=(1.0, 2.0, 1.5)) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    pose[:3, 3] = t
    return pose


def _frame(i: int, *, instances: bool = True) -> Frame:
    rng = np.random.default_rng(i)
    depth = rng.uniform(0.5, 4.0, (H, W)).astype(np.float32)
    depth[0, :3] = np.nan
    inst = rng.integers(0, 5, (H, W)).astype(np.uint16) if instances else None
    return Frame(id=f"{i:06d}", color=rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
                 depth_m=depth, pose=_pose(0.3 * i), K=K, instances=inst, time=0.1 * i)


@pytest.fixture
def frames_dir(tmp_path):
    return write_frames(tmp_path / "scene" / "frames", [_frame(i) for i in range(3)])


def _edit_index(folder, fn):
    path = folder / "frames.json"
    doc = json.loads(path.read_text())
    fn(doc)
    path.write_text(json.dumps(doc))


def test_round_trip(frames_dir):
    originals = [_frame(i) for i in range(3)]
    index = read_frames_index(frames_dir.parent)  # a scene folder resolves to its frames/
    assert len(index.frames) == 3 and index.skipped == {}
    stats = FrameStats()
    got = list(iter_frames(frames_dir, stats=stats))
    assert [f.id for f in got] == ["000000", "000001", "000002"]
    for a, b in zip(originals, got):
        assert np.array_equal(a.color, b.color)
        assert np.array_equal(a.instances, b.instances)
        assert b.depth_m.dtype == np.float32
        assert np.array_equal(np.isnan(a.depth_m), np.isnan(b.depth_m))
        np.testing.assert_allclose(b.depth_m, a.depth_m, atol=0.51e-3, equal_nan=True)  # mm
        np.testing.assert_allclose(b.pose, a.pose)
        np.testing.assert_allclose(b.K, K)
        assert b.time == pytest.approx(a.time)
    assert stats.read == 3 and stats.listed == 3
    assert stats.missing_depth_share == pytest.approx(3 / (W * H))
    assert has_frames(frames_dir.parent) and not has_frames(frames_dir / "color")


def test_without_instances_and_per_frame_intrinsics(tmp_path):
    f0 = _frame(0, instances=False)
    f1 = _frame(1, instances=False)
    f1.K = intrinsics_matrix(25.0, 25.0, 7.0, 6.5)
    folder = write_frames(tmp_path / "f", [f0, f1])
    got = list(iter_frames(folder))
    assert got[0].instances is None
    np.testing.assert_allclose(got[1].K, f1.K)
    np.testing.assert_allclose(got[0].K, K)


def test_depth_to_png_drops_out_of_range():
    d = np.array([[np.nan, -1.0, 0.0004, 1.234, 70.0]], dtype=np.float32)
    assert depth_to_png(d).tolist() == [[0, 0, 0, 1234, 0]]
    assert depth_to_png(d, 100.0).tolist() == [[0, 0, 0, 123, 7000]]


def test_empty_write_and_empty_index(tmp_path, frames_dir):
    with pytest.raises(InputError, match="no frames to write"):
        write_frames(tmp_path / "none", [])
    assert not (tmp_path / "none").exists()
    _edit_index(frames_dir, lambda d: d.update(frames=[]))
    with pytest.raises(InputError, match="lists no frames"):
        read_frames_index(frames_dir)


def test_not_a_frames_folder(tmp_path):
    with pytest.raises(InputError, match="no frames.json"):
        read_frames_index(tmp_path)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.update(schema="2.0"), "schema '2.0'"),
        (lambda d: d.update(width=0), "width must be a positive integer"),
        (lambda d: d.update(depth_scale=-1), "depth_scale must be > 0"),
        (lambda d: d["intrinsics"].update(cx=40.0), r"do not fit a 16x12 image"),
        (lambda d: d["intrinsics"].pop("fy"), "needs fx, fy, cx, cy"),
        (lambda d: d.update(camera="opengl"), "only 'opencv'"),
        (lambda d: d["frames"][1].update(pose=[[1, 0], [0, 1]]), "pose must be 4x4"),
        (lambda d: d["frames"][1].update(pose="x"), "pose must be"),
        (lambda d: d["frames"][2].pop("depth"), "3 frames listed but 3 colour and 2 depth"),
        (lambda d: d["frames"][0].update(color="color/missing.png"), "3 frames listed but 2 col"),
        (lambda d: d["frames"][0].update(color="/etc/passwd"), "must be relative"),
        (lambda d: d["frames"][0].update(instances="instances/nope.png"), "does not exist"),
        (lambda d: d["frames"][1].update(id="000000"), "listed twice"),
        (lambda d: d["frames"][1].update(width=20), "gives no intrinsics of its own"),
    ],
)
def test_malformed_index(frames_dir, edit, message):
    _edit_index(frames_dir, edit)
    with pytest.raises(InputError, match=message) as e:
        read_frames_index(frames_dir)
    assert "frames.json" in str(e.value) and "\n" not in str(e.value)


def test_bad_json(frames_dir):
    (frames_dir / "frames.json").write_text("{nope")
    with pytest.raises(InputError, match="not readable JSON"):
        read_frames_index(frames_dir)


def test_nan_and_non_rigid_poses_are_skipped_and_counted(frames_dir, caplog):
    def edit(d):
        d["frames"][0]["pose"][0][3] = float("nan")
        d["frames"][1]["pose"][0][0] = 2.0  # a scale, not a rotation

    _edit_index(frames_dir, edit)  # json writes NaN, as numpy-made indexes do
    with caplog.at_level(logging.WARNING):
        index = read_frames_index(frames_dir)
    assert index.skipped == {"nan_pose": 1, "non_rigid_pose": 1}
    assert [s.id for s in index.frames] == ["000002"]
    assert "skipped" in caplog.text
    stats = FrameStats()
    assert [f.id for f in iter_frames(frames_dir, stats=stats)] == ["000002"]
    assert stats.skipped == {"nan_pose": 1, "non_rigid_pose": 1} and stats.listed == 3


def test_all_poses_bad_is_refused(frames_dir):
    _edit_index(frames_dir, lambda d: [f.update(pose=(2 * np.eye(4)).tolist()) for f in d["frames"]])
    with pytest.raises(InputError, match="no usable frames"):
        read_frames_index(frames_dir)


def test_frame_without_depth_is_skipped(frames_dir, caplog):
    Image.fromarray(np.zeros((H, W), np.uint16)).save(frames_dir / "depth" / "000001.png")
    stats = FrameStats()
    with caplog.at_level(logging.WARNING):
        ids = [f.id for f in iter_frames(frames_dir, stats=stats)]
    assert ids == ["000000", "000002"]
    assert stats.skipped == {"no_depth": 1} and stats.read == 2
    assert "no valid depth" in caplog.text


def test_image_of_wrong_size(frames_dir):
    Image.fromarray(np.zeros((H + 1, W, 3), np.uint8)).save(frames_dir / "color" / "000001.png")
    with pytest.raises(InputError, match=r"000001.png: is 16x13, frames.json says 16x12"):
        list(iter_frames(frames_dir))


def test_eight_bit_depth_is_refused(frames_dir):
    Image.fromarray(np.ones((H, W), np.uint8)).save(frames_dir / "depth" / "000000.png")
    with pytest.raises(InputError, match="depth must be a 16-bit"):
        list(iter_frames(frames_dir))


def test_unreadable_image(frames_dir):
    (frames_dir / "color" / "000002.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match="000002.png: not a readable image"):
        list(iter_frames(frames_dir))


def test_jpg_colour_is_read(frames_dir):
    Image.fromarray(np.full((H, W, 3), 128, np.uint8)).save(frames_dir / "color" / "a.jpg")
    _edit_index(frames_dir, lambda d: d["frames"][0].update(color="color/a.jpg"))
    first = next(iter(iter_frames(frames_dir)))
    assert first.color.shape == (H, W, 3) and abs(int(first.color.mean()) - 128) <= 2


def test_meta_round_trip_and_bad_meta(tmp_path):
    folder = write_frames(tmp_path / "f", [_frame(0)], meta={"renderer": "x", "settings": {"w": 1}})
    assert read_frames_index(folder).meta == {"renderer": "x", "settings": {"w": 1}}
    _edit_index(folder, lambda d: d.update(meta=[1]))
    with pytest.raises(InputError, match="'meta' must be an object"):
        read_frames_index(folder)
