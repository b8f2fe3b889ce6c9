"""Turning levels onto their walls' axes: the angle, the turn and its inverse, the wrapped segmenter."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from shapely import affinity
from shapely.geometry import box
from test_geometric import scan_raster

from questmaps.errors import InputError
from questmaps.raster.grid import GridSpec, Raster
from questmaps.segment.align import AlignedSegmenter, Turn, wall_angle
from questmaps.segment.maskrcnn.model import ROOM_CLASS
from questmaps.segment.maskrcnn.predict import Detections
from questmaps.segment.polygons import polygon_to_mask

# a hallway along two rooms: long narrow rooms are what axis-aligned boxes fit worst on a diagonal
ROOMS = [box(0.0, 0.0, 4.0, 3.0), box(4.15, 0.0, 8.0, 3.0), box(0.0, 3.15, 8.0, 4.4)]
DOORS = [(box(1.5, 3.0, 2.4, 3.15), "lintel"), (box(5.5, 3.0, 6.4, 3.15), "lintel"),
         (box(4.0, 1.0, 4.15, 1.9), "lintel")]


def turned_house(deg: float, **kw) -> tuple[Raster, list]:
    """The scan raster of the three rooms turned by ``deg`` (counter-clockwise, world XY), and the rooms."""
    rooms = [affinity.rotate(r, deg, origin=(0, 0)) for r in ROOMS]
    doors = [(affinity.rotate(d, deg, origin=(0, 0)), k) for d, k in DOORS]
    return scan_raster(rooms, doors, **kw), rooms


@pytest.mark.parametrize("deg", [-38.0, -12.5, 0.0, 7.0, 23.3, 44.0])
def test_the_wall_angle_is_the_turn_of_the_building(deg):
    raster, _ = turned_house(deg, outliers=0.01)
    got = wall_angle(raster)
    # rows run along world +y, so the angle in cell coordinates is the world angle; modulo 90
    diff = (got - deg + 45.0) % 90.0 - 45.0
    assert abs(diff) < 0.3, (deg, got)


def test_no_walls_no_angle():
    grid = GridSpec(0, 0, 0.05, 40, 30)
    raster = Raster(density=np.full(grid.shape, 0.2, np.float32), o_ceiling=np.zeros(grid.shape, bool),
                    o_floor=np.zeros(grid.shape, bool), grid=grid, level=0, floor_z=0.0, ceiling_z=2.5)
    assert wall_angle(raster) is None


def test_a_turn_and_its_inverse_give_the_mask_back():
    raster, rooms = turned_house(31.0)
    seen = raster.density > 0
    turn = Turn.onto_axes(seen, 31.0, margin=3)
    onto = turn.forward(seen.astype(np.float32)) > 0.5
    assert abs(int(onto.sum()) - int(seen.sum())) < 0.03 * seen.sum()  # nothing cut off the canvas
    # on the canvas the building's walls run along the axes: its footprint nearly fills its box
    rows, cols = np.nonzero(onto)
    fill = onto.sum() / ((np.ptp(rows) + 1) * (np.ptp(cols) + 1))
    assert fill > 0.9
    for poly in rooms:
        m = polygon_to_mask(poly, raster.grid)
        back = turn.backward(turn.forward(m.astype(np.float32)), raster.grid.shape) > 0.5
        iou = (back & m).sum() / (back | m).sum()
        assert iou > 0.93


class FreeSpaceDetector:
    """Stands in for the Mask R-CNN: each region of free floor (density, not a slice cell) is a room.

    Records the wall angle of every input it is shown, so a test can see what it was given.
    """

    name = "free"
    mode = "multi"
    mask_threshold = 0.5
    min_room_m2 = 0.5
    min_transition_m2 = 0.0

    def __init__(self):
        self.score_threshold = 0.5
        self.seen_angles: list[float | None] = []
        self.shapes: list[tuple[int, int]] = []

    def detect(self, channels, *, cell):
        from scipy import ndimage

        d, oc, of = channels
        h, w = d.shape
        grid = GridSpec(0, 0, cell, w, h)
        self.seen_angles.append(wall_angle(Raster(density=d, o_ceiling=oc > 0.5, o_floor=of > 0.5, grid=grid,
                                                  level=0, floor_z=0.0, ceiling_z=2.5)))
        self.shapes.append((h, w))
        free = (d > 0) & (oc < 0.5) & (of < 0.5)
        lab, n = ndimage.label(ndimage.binary_opening(free, iterations=2))
        probs = np.stack([(lab == k).astype(np.float32) for k in range(1, n + 1)]) if n else \
            np.zeros((0, h, w), np.float32)
        return Detections(np.full(n, ROOM_CLASS, np.int64), np.linspace(0.9, 0.8, n).astype(np.float32), probs,
                          np.zeros((n, 4), np.float32)), "as is"

    def segment_channels(self, channels, *, grid, level=0):
        raise AssertionError("not reached for observed rasters")


def test_the_detector_sees_the_level_on_its_axes_and_the_rooms_come_back_on_the_scan_grid():
    raster, rooms = turned_house(27.0)
    det = FreeSpaceDetector()
    seg = AlignedSegmenter(det).segment(raster)
    assert abs(det.seen_angles[0]) < 0.3  # the walls reach the detector on the grid axes
    assert seg.grid == raster.grid and seg.method == "free+align"
    assert any("turned -27.0 deg" in n for n in seg.notes)
    assert len(seg.rooms) == 3
    covered = np.zeros(raster.grid.shape, int)
    for r in seg.rooms:
        assert r.mask.shape == raster.grid.shape
        covered += r.mask
    assert covered.max() <= 1
    for poly in rooms:
        gt = polygon_to_mask(poly, raster.grid)
        best = max((gt & r.mask).sum() / (gt | r.mask).sum() for r in seg.rooms)
        assert best > 0.8


def test_levels_on_the_axes_and_levels_without_walls_go_in_as_they_are():
    raster, _ = turned_house(0.4)
    det = FreeSpaceDetector()
    seg = AlignedSegmenter(det, min_angle_deg=1.0).segment(raster)
    assert det.shapes == [raster.grid.shape]
    assert any("not turned (walls within 1 deg of the axes)" in n for n in seg.notes)
    bare = replace(raster, o_ceiling=np.zeros_like(raster.o_ceiling), o_floor=np.zeros_like(raster.o_floor))
    seg = AlignedSegmenter(FreeSpaceDetector()).segment(bare)
    assert any("no walls to align to" in n for n in seg.notes)


def test_settings_are_checked(tmp_path):
    from questmaps.config import AlignConfig, load_config

    params = tmp_path / "p.yaml"
    params.write_text("segmenter:\n  align:\n    enabled: true\n    step: 2\n")
    with pytest.raises(InputError, match="segmenter.align.step"):
        load_config(params)
    with pytest.raises(InputError, match="min_angle_deg"):
        AlignedSegmenter(FreeSpaceDetector(), min_angle_deg=50)
    seg = AlignedSegmenter.from_config(FreeSpaceDetector(), AlignConfig(min_angle_deg=2, margin_m=0.2))
    assert seg.min_angle_deg == 2.0 and seg.margin_m == 0.2


def test_the_shipped_network_turned_and_voted_on_a_turned_house():
    from dataclasses import replace
    from pathlib import Path

    from questmaps.config import TTAConfig, default_config
    from questmaps.segment.build import build_segmenter
    from questmaps.segment.tta import TTASegmenter

    ckpt = Path(__file__).resolve().parent.parent / "models" / "segmenter-compact-multi.pt"
    cfg = default_config()
    cfg = cfg.replace(segmenter=replace(cfg.segmenter, tta=TTAConfig(transforms=("flip",))))
    seg = build_segmenter(cfg, name="maskrcnn", checkpoint=ckpt, doorways=False, corridors=False, doorway_network=False)
    assert isinstance(seg, AlignedSegmenter) and isinstance(seg.detector, TTASegmenter)
    assert seg.describe() == f"maskrcnn ({ckpt.name}, test-time augmentation x2, turned onto the walls' axes)"
    raster, _ = turned_house(33.0)
    out = seg.segment(raster)
    assert any("turned -33.0 deg" in n for n in out.notes)
    assert out.method == "maskrcnn:compact:multi+tta2+align"
    covered = np.zeros(raster.grid.shape, int)
    for inst in out.rooms:
        assert inst.mask.shape == raster.grid.shape and 0.5 <= inst.score <= 1.0
        covered += inst.mask
    assert covered.max() <= 1
    plain = build_segmenter(cfg, name="maskrcnn", checkpoint=ckpt, tta=False, align=False, doorways=False, corridors=False,
                            doorway_network=False)
    assert plain.describe() == f"maskrcnn ({ckpt.name})"


def two_wings(deg_b: float) -> tuple[Raster, list]:
    """Two copies of the three rooms side by side, the second turned by ``deg_b`` against the
    first: a building whose wings' walls run in two directions."""
    a = [affinity.translate(r, -10.0, 0.0) for r in ROOMS]
    b = [affinity.translate(affinity.rotate(r, deg_b, origin=(0, 0)), 2.0, 0.0) for r in ROOMS]
    doors = [(affinity.translate(d, -10.0, 0.0), k) for d, k in DOORS]
    doors += [(affinity.translate(affinity.rotate(d, deg_b, origin=(0, 0)), 2.0, 0.0), k) for d, k in DOORS]
    return scan_raster(a + b, doors), a + b


def test_wings_in_two_directions_are_found_and_mapped():
    from questmaps.segment.align import direction_regions, wall_directions

    raster, rooms = two_wings(30.0)
    dirs = wall_directions(raster, max_directions=3)
    assert len(dirs) == 2
    assert sorted(round(d) for d in dirs) == [0, 30]
    regions = direction_regions(raster, dirs)
    zero = int(np.argmin(np.abs(dirs)))
    for k, poly in enumerate(rooms):
        m = polygon_to_mask(poly, raster.grid)
        share = (regions[m] == zero).mean()
        assert share > 0.9 if k < 3 else share < 0.1, (k, share)
    # one building on its axes, or turned as a whole: one direction
    single, _ = turned_house(23.3)
    assert len(wall_directions(single, max_directions=3)) == 1


def test_each_wing_is_read_from_the_pass_turned_onto_its_own_walls():
    raster, rooms = two_wings(30.0)
    det = FreeSpaceDetector()
    seg = AlignedSegmenter(det, max_directions=3).segment(raster)
    assert len(det.shapes) == 2  # one pass per direction
    assert any("2 wall directions" in n for n in seg.notes)
    assert len(seg.rooms) == 6
    covered = np.zeros(raster.grid.shape, int)
    for r in seg.rooms:
        covered += r.mask
    assert covered.max() <= 1
    for poly in rooms:
        gt = polygon_to_mask(poly, raster.grid)
        assert max((gt & r.mask).sum() / (gt | r.mask).sum() for r in seg.rooms) > 0.8
    # with one direction allowed, one pass as before
    det1 = FreeSpaceDetector()
    AlignedSegmenter(det1, max_directions=1).segment(raster)
    assert len(det1.shapes) == 1
    with pytest.raises(InputError, match="max_directions"):
        AlignedSegmenter(FreeSpaceDetector(), max_directions=0)


def test_the_turned_canvas_is_the_one_every_seen_cell_gives():
    # onto_axes reads each row's first and last seen cell; the canvas must be the one that the
    # corners of every seen cell span
    rng = np.random.default_rng(11)
    for _ in range(60):
        h, w = (int(v) for v in rng.integers(5, 120, 2))
        seen = rng.random((h, w)) > rng.uniform(0.3, 0.99)
        angle, margin = float(rng.uniform(-45, 45)), int(rng.integers(0, 6))
        turn = Turn.onto_axes(seen, angle, margin=margin)
        rows, cols = np.nonzero(seen)
        if not rows.size:
            rows, cols = np.array([0, h - 1]), np.array([0, w - 1])
        a = np.radians(-angle)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        corners = np.concatenate([np.stack([cols + dx, rows + dy], 1) for dx in (0, 1) for dy in (0, 1)])
        turned = corners @ rot.T
        lo, hi = np.floor(turned.min(0)) - margin, np.ceil(turned.max(0)) + margin
        assert turn.shape == (int(hi[1] - lo[1]), int(hi[0] - lo[0]))
        assert np.allclose(turn.matrix[:, 2], -lo)
