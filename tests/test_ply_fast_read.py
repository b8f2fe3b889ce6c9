"""Binary PLY files read straight into numpy give what open3d reads; other layouts still go
through open3d."""

from __future__ import annotations

import numpy as np
import pytest

from questmaps.io import pointcloud as pc


def _write(path, fields, rows):
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(rows)}"]
    header += [f"property {t} {n}" for n, t in fields]
    header.append("end_header")
    path.write_bytes(("\n".join(header) + "\n").encode() + rows.tobytes())


@pytest.mark.parametrize("coord", ["float", "double"])
@pytest.mark.parametrize("with_rgb", [True, False])
def test_fast_path_matches_open3d(tmp_path, monkeypatch, coord, with_rgb):
    rng = np.random.default_rng(0)
    n = 500
    fields = [("x", coord), ("y", coord), ("z", coord), ("nx", "float")]
    if with_rgb:
        fields += [("red", "uchar"), ("green", "uchar"), ("blue", "uchar")]
    dt = np.dtype([(n_, pc._PLY_DTYPES[t]) for n_, t in fields])
    rows = np.zeros(n, dt)
    for a in "xy":
        rows[a] = rng.uniform(0, 8, n)
    rows["z"] = np.tile([0.0, 2.6], n // 2) + rng.normal(0, 0.01, n)
    if with_rgb:
        for c in ("red", "green", "blue"):
            rows[c] = rng.integers(0, 256, n)
    path = tmp_path / "cloud.ply"
    _write(path, fields, rows)
    with path.open("rb") as fh:
        assert pc._read_binary_ply(path, fh.read(4096)) is not None  # the fast path is taken
    fast = pc.read_points(path, check_up_axis=False)
    monkeypatch.setattr(pc, "_read_binary_ply", lambda *a: None)
    slow = pc.read_points(path, check_up_axis=False)
    assert np.array_equal(fast[0], slow[0])
    assert (fast[1] is None) == (slow[1] is None) and (fast[1] is None or np.array_equal(fast[1], slow[1]))


def test_other_layouts_fall_back(tmp_path):
    path = tmp_path / "a.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                    "property float z\nend_header\n0 0 0\n")
    with path.open("rb") as fh:
        assert pc._read_binary_ply(path, fh.read(4096)) is None
    path.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\n"
                     b"property float y\nproperty float z\nproperty float red\nend_header\n" + bytes(16))
    with path.open("rb") as fh:
        assert pc._read_binary_ply(path, fh.read(4096)) is not None  # float 'red' alone: no colours
