"""Thin boxes reach back to the surface behind them in the scan (questmaps.objects.support): a
picture to its wall, a rug to the floor; boxes in the open stay as they are."""

import numpy as np
import pytest

from questmaps.config import ObjectMapConfig
from questmaps.errors import InputError
from questmaps.objects.boxes import OrientedBox, box_iou_matrix
from questmaps.objects.support import back_thin_boxes, support_depth

RNG = np.random.default_rng(0)


def _plane(n, x, y, z, noise=0.003):
    """n points uniformly over the axis-aligned rectangle given by the (lo, hi) ranges (a
    number: that coordinate, with noise)."""
    cols = []
    for v in (x, y, z):
        cols.append(RNG.uniform(*v, n) if isinstance(v, tuple) else v + RNG.normal(0, noise, n))
    return np.c_[tuple(cols)]


def _wall_with_picture(face_y=0.025, hole=True):
    """A wall at y = 0 (its face towards +y) and a picture 2.5 cm thick on it, x 1.5-2.3, z 1.2-1.8:
    the scan sees the picture's face and the wall around it."""
    wall = _plane(200_000, (0.0, 4.0), 0.0, (0.0, 2.5))
    if hole:
        wall = wall[~((wall[:, 0] > 1.5) & (wall[:, 0] < 2.3) & (wall[:, 2] > 1.2) & (wall[:, 2] < 1.8))]
    pic = _plane(5000, (1.5, 2.3), face_y, (1.2, 1.8))
    return np.vstack([wall, pic]).astype(np.float32)


def _gt_picture():
    return OrientedBox.from_yaw([1.9, 0.0125, 1.5], [0.8, 0.025, 0.6])


def test_a_picture_reaches_back_to_its_wall():
    scan = _wall_with_picture()
    seen = OrientedBox.from_yaw([1.9, 0.025, 1.5], [0.8, 0.012, 0.6])  # the face, 1.2 cm of noise
    (out,), n = back_thin_boxes([seen], scan)
    assert n == 1
    y0, y1 = out.center[1] - out.extent[1] / 2, out.center[1] + out.extent[1] / 2
    assert y0 == pytest.approx(0.0, abs=0.004) and y1 == pytest.approx(0.031, abs=1e-6)  # front face kept
    assert np.allclose(out.extent[[0, 2]], [0.8, 0.6]) and np.allclose(out.center[[0, 2]], [1.9, 1.5])
    gt = [_gt_picture()]
    before, after = box_iou_matrix([seen], gt)[0, 0], box_iou_matrix([out], gt)[0, 0]
    assert before < 0.25 < after


def test_a_rug_reaches_down_to_the_floor():
    floor = _plane(200_000, (0.0, 4.0), (0.0, 4.0), 0.0)
    floor = floor[~((floor[:, 0] > 1) & (floor[:, 0] < 2.5) & (floor[:, 1] > 1) & (floor[:, 1] < 2))]
    rug = _plane(8000, (1.0, 2.5), (1.0, 2.0), 0.012)
    scan = np.vstack([floor, rug])
    seen = OrientedBox.from_yaw([1.75, 1.5, 0.012], [1.5, 1.0, 0.01])
    (out,), n = back_thin_boxes([seen], scan)
    assert n == 1
    z0, z1 = out.z_range()
    assert z0 == pytest.approx(0.0, abs=0.004) and z1 == pytest.approx(0.017, abs=1e-6)


@pytest.mark.parametrize("case", ["thick", "in the open", "clutter behind", "already there"])
def test_boxes_left_as_they_are(case):
    scan = _wall_with_picture()
    if case == "thick":  # a cabinet 40 cm deep is not a thin object
        box = OrientedBox.from_yaw([1.9, 0.2, 1.0], [0.8, 0.4, 1.0])
    elif case == "in the open":  # a screen 60 cm out from the wall: nothing within reach
        box = OrientedBox.from_yaw([1.9, 0.6, 1.5], [0.8, 0.02, 0.6])
    elif case == "clutter behind":  # points behind it, but spread over 10 cm: no surface
        scan = np.vstack([_plane(3000, (0.5, 3.5), (0.02, 0.12), (0.5, 2.5)),
                          _plane(3000, (1.5, 2.3), 0.13, (1.2, 1.8))])
        box = OrientedBox.from_yaw([1.9, 0.13, 1.5], [0.8, 0.01, 0.6])
    else:  # the box's back face is on the wall already
        box = _gt_picture()
    (out,), n = back_thin_boxes([box], scan)
    assert n == 0 and out is box


def test_the_side_is_the_one_with_the_surface():
    scan = _wall_with_picture()
    seen = OrientedBox.from_yaw([1.9, 0.025, 1.5], [0.8, 0.012, 0.6])
    side, depth = support_depth(seen, scan)
    # the box's thin axis is its axis 1; the wall lies towards -y
    assert side * seen.axes[1, 1] < 0 and depth == pytest.approx(0.025, abs=0.004)


def test_no_scan_or_no_thin_boxes_change_nothing():
    boxes = [OrientedBox.from_yaw([0, 0, 0.5], [1, 1, 1])]
    assert back_thin_boxes(boxes, np.zeros((0, 3)))[1] == 0
    assert back_thin_boxes(boxes, _wall_with_picture())[0] == boxes


def test_the_setting():
    assert ObjectMapConfig().thin_backing_m == 0.05
    assert "thin_backing_m" not in ObjectMapConfig().fuse_kwargs()
    with pytest.raises(InputError, match="thin_backing_m"):
        ObjectMapConfig(thin_backing_m=-1)


def test_the_object_map_backs_its_boxes_only_onto_a_registered_scan(tmp_path, monkeypatch):
    from object_fixtures import render_frames
    from test_object_map_eval import SourceFeatures

    import questmaps.objects.export as export
    from questmaps.io.frames import write_frames
    from questmaps.objects.masks import ProvidedMaskGenerator

    write_frames(tmp_path / "frames", render_frames(n_views=6))
    calls = []

    def spy(boxes, points, **kw):
        calls.append((len(boxes), len(points), kw))
        return list(boxes), 0

    monkeypatch.setattr(export, "back_thin_boxes", spy)
    scan = np.zeros((10, 3), np.float32)

    def run(reference=scan, **cfg):
        export.build_object_map(tmp_path / "frames", mask_generator=ProvidedMaskGenerator(),
                                feature_extractor=SourceFeatures(), progress=False,
                                config=ObjectMapConfig(refine_poses=False, **cfg), reference_points=reference)

    run()
    assert calls == [(2, 10, {"max_thickness_m": 0.05})]
    run(register_to_scan=False)
    run(thin_backing_m=0.0)
    run(reference=None)
    assert len(calls) == 1
