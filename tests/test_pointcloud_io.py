"""Point-cloud readers and writers: formats, colours, and every bad-input case."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from cloud_fixtures import house_points

from questmaps.errors import InputError
from questmaps.io.pointcloud import looks_like_millimetres, read_points, write_points


@pytest.fixture(scope="module")
def cloud():
    pts, _ = house_points(0, size=(9.0, 7.0), split_x=5.0)
    colors = np.random.default_rng(0).integers(0, 256, size=pts.shape).astype(np.uint8)
    return pts, colors


@pytest.mark.parametrize("suffix", [".ply", ".npz", ".xyz"])
@pytest.mark.parametrize("with_colors", [True, False])
def test_write_read_round_trip(tmp_path, cloud, suffix, with_colors):
    pts, colors = cloud
    path = write_points(tmp_path / f"c{suffix}", pts, colors if with_colors else None)
    got, got_colors = read_points(path)
    assert got.dtype == np.float32 and got.shape == pts.shape
    np.testing.assert_allclose(got, pts, atol=2e-6)
    if with_colors:
        assert got_colors.dtype == np.uint8
        np.testing.assert_array_equal(got_colors, colors)
    else:
        assert got_colors is None
    assert not list(tmp_path.glob(".*tmp*")), "no temporary file left behind"


def test_pcd_read_through_open3d(tmp_path, cloud):
    from questmaps.o3d import o3d

    pts, colors = cloud
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64)))
    pc.colors = o3d.utility.Vector3dVector(colors / 255.0)
    path = tmp_path / "c.pcd"
    assert o3d.io.write_point_cloud(str(path), pc)
    got, got_colors = read_points(path)
    np.testing.assert_allclose(got, pts, atol=1e-5)
    assert np.abs(got_colors.astype(int) - colors).max() <= 1


def test_npy_columns(tmp_path, cloud):
    pts, colors = cloud
    np.save(tmp_path / "xyz.npy", pts.astype(np.float64))
    got, c = read_points(tmp_path / "xyz.npy")
    assert got.dtype == np.float32 and c is None
    # 6 columns: x y z r g b with colours as floats in [0, 1]
    np.save(tmp_path / "xyzrgb.npy", np.hstack([pts, colors / 255.0]))
    got, c = read_points(tmp_path / "xyzrgb.npy")
    np.testing.assert_array_equal(c, colors)
    # 4 columns: an intensity column is ignored
    np.save(tmp_path / "xyzi.npy", np.hstack([pts, np.ones((len(pts), 1))]))
    got, c = read_points(tmp_path / "xyzi.npy")
    assert c is None and got.shape == pts.shape


def test_npz_first_wide_array_and_rgb_key(tmp_path, cloud):
    pts, colors = cloud
    np.savez(tmp_path / "a.npz", ids=np.arange(len(pts)), xyz=pts, rgb=colors)
    got, c = read_points(tmp_path / "a.npz")
    np.testing.assert_array_equal(got, pts)
    np.testing.assert_array_equal(c, colors)


def test_text_variants(tmp_path, cloud):
    pts, colors = cloud
    sub, col = pts[:500], colors[:500]
    # comma separated, with a header line and a comment
    lines = ["# exported", "x,y,z,r,g,b"] + [
        f"{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},{c[0]},{c[1]},{c[2]}" for p, c in zip(sub, col)
    ]
    (tmp_path / "a.txt").write_text("\n".join(lines) + "\n")
    got, c = read_points(tmp_path / "a.txt", check_up_axis=False)
    np.testing.assert_allclose(got, sub, atol=1e-5)
    np.testing.assert_array_equal(c, col)
    # Leica .pts: a count line, then x y z intensity r g b
    lines = [str(len(sub))] + [
        f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f} -1200 {c[0]} {c[1]} {c[2]}" for p, c in zip(sub, col)
    ]
    (tmp_path / "a.pts").write_text("\n".join(lines) + "\n")
    got, c = read_points(tmp_path / "a.pts", check_up_axis=False)
    np.testing.assert_allclose(got, sub, atol=1e-5)
    np.testing.assert_array_equal(c, col)


def _err(path, **kw) -> str:
    with pytest.raises(InputError) as info:
        read_points(path, **kw)
    msg = str(info.value)
    assert str(path) in msg, "the message names the file"
    assert "\n" not in msg, "one line"
    return msg


def test_missing_and_unsupported(tmp_path):
    assert "not found" in _err(tmp_path / "nope.ply")
    (tmp_path / "a.las").write_bytes(b"LASF")
    assert "unsupported" in _err(tmp_path / "a.las")
    (tmp_path / "empty.xyz").write_text("")
    assert "empty" in _err(tmp_path / "empty.xyz")


def test_corrupt_files(tmp_path, cloud):
    pts, _ = cloud
    good = write_points(tmp_path / "good.ply", pts)
    data = good.read_bytes()
    (tmp_path / "trunc.ply").write_bytes(data[: len(data) // 2])
    assert "corrupt" in _err(tmp_path / "trunc.ply")
    from questmaps.o3d import o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64)))
    o3d.io.write_point_cloud(str(tmp_path / "good.pcd"), pcd)
    data = (tmp_path / "good.pcd").read_bytes()
    (tmp_path / "trunc.pcd").write_bytes(data[: len(data) * 2 // 3])
    assert "corrupt" in _err(tmp_path / "trunc.pcd")
    assert len(read_points(tmp_path / "good.pcd")[0]) == len(pts)
    for suffix in (".ply", ".pcd"):  # ASCII files cut short
        o3d.io.write_point_cloud(str(tmp_path / f"ascii{suffix}"), pcd, write_ascii=True)
        text = (tmp_path / f"ascii{suffix}").read_text()
        (tmp_path / f"cut{suffix}").write_text(text[: len(text) // 2])
        assert "corrupt" in _err(tmp_path / f"cut{suffix}")
        assert len(read_points(tmp_path / f"ascii{suffix}")[0]) == len(pts)
    (tmp_path / "notply.ply").write_bytes(b"\x00\x01garbage" * 10)
    assert "not a PLY" in _err(tmp_path / "notply.ply")
    (tmp_path / "bad.pcd").write_text("hello\n")
    assert "PCD" in _err(tmp_path / "bad.pcd")
    (tmp_path / "bad.npy").write_bytes(b"\x93NUMPY garbage")
    assert "unreadable" in _err(tmp_path / "bad.npy")
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 garbage")
    assert "unreadable" in _err(tmp_path / "bad.npz")
    (tmp_path / "bin.xyz").write_bytes(bytes(range(256)) * 4)
    assert "binary" in _err(tmp_path / "bin.xyz")
    (tmp_path / "words.xyz").write_text("1 2 3\n4 five 6\n")
    assert "unparseable" in _err(tmp_path / "words.xyz")
    (tmp_path / "header_only.xyz").write_text("x y z\n")
    assert "no numeric rows" in _err(tmp_path / "header_only.xyz")


def test_bad_arrays(tmp_path, cloud):
    pts, _ = cloud
    np.save(tmp_path / "objs.npy", np.array(["a", "b"]))
    assert "non-numeric" in _err(tmp_path / "objs.npy")
    np.save(tmp_path / "flat.npy", pts[:, 0])
    assert "2D" in _err(tmp_path / "flat.npy")
    np.save(tmp_path / "none.npy", np.zeros((0, 3), np.float32))
    assert "no points" in _err(tmp_path / "none.npy")
    np.savez(tmp_path / "narrow.npz", a=np.zeros((4, 2)))
    assert "no 'points' array" in _err(tmp_path / "narrow.npz")
    np.savez(tmp_path / "mismatch.npz", points=pts, colors=np.zeros((3, 3), np.uint8))
    assert "do not match" in _err(tmp_path / "mismatch.npz")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite(tmp_path, cloud, bad):
    pts = cloud[0].copy()
    pts[[3, 17], 1] = bad
    np.save(tmp_path / "nf.npy", pts)
    assert "2 of" in _err(tmp_path / "nf.npy") and "NaN/inf" in _err(tmp_path / "nf.npy")


def test_two_d_only(tmp_path, cloud):
    pts = cloud[0]
    np.save(tmp_path / "xy.npy", pts[:, :2])
    assert "2D-only" in _err(tmp_path / "xy.npy")
    flat = pts.copy()
    flat[:, 2] = 1.25
    np.save(tmp_path / "plane.npy", flat)
    assert "same z" in _err(tmp_path / "plane.npy")
    (tmp_path / "xy.xyz").write_text("\n".join(f"{x} {y}" for x, y in pts[:50, :2]))
    assert "2D-only" in _err(tmp_path / "xy.xyz")


def test_millimetres_refused_or_converted(tmp_path, cloud, caplog):
    pts = cloud[0]
    np.save(tmp_path / "mm.npy", pts * 1000.0)
    assert looks_like_millimetres(pts * 1000.0) and not looks_like_millimetres(pts)
    assert "--units mm" in _err(tmp_path / "mm.npy")
    got, _ = read_points(tmp_path / "mm.npy", units="mm")
    np.testing.assert_allclose(got, pts, rtol=1e-5, atol=1e-5)
    with caplog.at_level(logging.WARNING):
        got2, _ = read_points(tmp_path / "mm.npy", allow_mm_conversion=True)
    np.testing.assert_allclose(got2, got)
    assert "millimetres" in caplog.text
    # units="m" trusts the file
    raw, _ = read_points(tmp_path / "mm.npy", units="m", check_up_axis=False)
    assert raw.max() > 1000
    with pytest.raises(InputError, match="unknown units"):
        read_points(tmp_path / "mm.npy", units="cm")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_not_z_up_is_refused(tmp_path, seed):
    rng = np.random.default_rng(seed)
    size = (float(rng.uniform(8, 14)), float(rng.uniform(6, 10)))
    pts, _ = house_points(seed, size=size, split_x=size[0] / 2, height=float(rng.uniform(2.4, 3.2)))
    np.save(tmp_path / "z.npy", pts)
    read_points(tmp_path / "z.npy")  # z-up passes
    np.save(tmp_path / "y.npy", pts[:, [0, 2, 1]])  # y-up
    assert "z-up" in _err(tmp_path / "y.npy")
    np.save(tmp_path / "x.npy", pts[:, [2, 1, 0]])  # x-up
    assert "z-up" in _err(tmp_path / "x.npy")


@pytest.mark.parametrize("seed", [4, 10])
def test_generated_scans_up_axis(tmp_path, seed):
    from questmaps.synth.generate import generate_scene

    scene = generate_scene(seed, difficulty={"points_target": 40_000}, threads=1)
    write_points(tmp_path / "scan.ply", scene.points, scene.colors)
    got, colors = read_points(tmp_path / "scan.ply")
    assert len(got) == len(scene.points) and colors is not None
    np.save(tmp_path / "y_up.npy", scene.points[:, [0, 2, 1]])
    assert "z-up" in _err(tmp_path / "y_up.npy")


def test_write_errors(tmp_path, cloud):
    pts, colors = cloud
    with pytest.raises(InputError, match="cannot write"):
        write_points(tmp_path / "a.pcd", pts)
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        write_points(tmp_path / "a.ply", pts[:, :2])
    with pytest.raises(InputError, match="do not match"):
        write_points(tmp_path / "a.ply", pts, colors[:5])
    assert not (tmp_path / "a.ply").exists()
