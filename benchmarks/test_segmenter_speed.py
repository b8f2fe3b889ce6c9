"""Compact Mask R-CNN inference time per scene level at the default resolution (target <= 1 s on CPU).

Uses the shipped checkpoint when present (its detections drive the post-processing cost), else an
untrained compact model of the same architecture with the score threshold at 0 (every detection
pasted: an upper bound on post-processing).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from questmaps.raster.grid import GridSpec, Raster
from questmaps.segment.maskrcnn.model import build_maskrcnn, resolve_arch
from questmaps.segment.maskrcnn.predict import MaskRCNNSegmenter, load_segmenter

SHIPPED = Path(__file__).resolve().parent.parent / "models" / "segmenter-compact-multi.pt"


def grid_house(rows: int = 3, cols: int = 4, room_m: float = 3.0, wall_m: float = 0.15, cell: float = 0.05,
               turn_deg: float = 0.0) -> Raster:
    """rows x cols box rooms with a 0.9 m doorway (lintel above) in every inner wall; ~256 px square.

    turn_deg: the house turned by this much about its centre (the grid grows to hold it).
    """
    side_x, side_y = cols * (room_m + wall_m) + wall_m, rows * (room_m + wall_m) + wall_m
    pad = 0.5
    a = np.radians(turn_deg)
    c, s = abs(np.cos(a)), abs(np.sin(a))
    ext_x, ext_y = side_x * c + side_y * s, side_x * s + side_y * c
    grid = GridSpec(-pad - (ext_x - side_x) / 2, -pad - (ext_y - side_y) / 2, cell, int((ext_x + 2 * pad) / cell),
                    int((ext_y + 2 * pad) / cell))
    xs, ys = grid.cell_centers()
    gx, gy = np.meshgrid(xs, ys)
    # house coordinates of each cell: turned back about the house centre
    dx, dy = gx - side_x / 2, gy - side_y / 2
    xx = dx * np.cos(a) + dy * np.sin(a) + side_x / 2
    yy = -dx * np.sin(a) + dy * np.cos(a) + side_y / 2
    pitch = room_m + wall_m
    in_house = (xx > 0) & (xx < side_x) & (yy > 0) & (yy < side_y)
    wall_x = np.mod(xx, pitch) < wall_m
    wall_y = np.mod(yy, pitch) < wall_m
    door_x = wall_x & (np.abs(np.mod(yy, pitch) - (wall_m + room_m / 2)) < 0.45) & (xx > wall_m) & (xx < side_x - wall_m)
    door_y = wall_y & (np.abs(np.mod(xx, pitch) - (wall_m + room_m / 2)) < 0.45) & (yy > wall_m) & (yy < side_y - wall_m)
    door = door_x | door_y
    wall = in_house & (wall_x | wall_y) & ~door
    density = np.where(wall, 1.0, np.where(in_house, 0.2, 0.0)).astype(np.float32)
    return Raster(density=density, o_ceiling=wall | door, o_floor=wall, grid=grid, level=0, floor_z=0.0, ceiling_z=2.6)


@pytest.fixture(scope="module")
def segmenter() -> MaskRCNNSegmenter:
    torch.set_num_threads(2)
    if SHIPPED.is_file():
        return load_segmenter(SHIPPED)
    model = build_maskrcnn(profile="compact", in_channels=3, image_size=256)
    meta = {"profile": "compact", "mode": "multi", "in_channels": 3, "image_size": 256, "max_cell_m": 0.1,
            "arch": resolve_arch("compact").to_dict()}
    return MaskRCNNSegmenter(model, meta=meta, score_threshold=0.0)


def test_compact_inference_per_scene(benchmark, segmenter):
    raster = grid_house()
    assert max(raster.grid.shape) <= 280
    seg = benchmark.pedantic(segmenter.segment, args=(raster,), rounds=5, warmup_rounds=1)
    assert seg.method.startswith("maskrcnn:compact")


def test_compact_inference_with_tta_per_scene(benchmark, segmenter):
    """The same level with params.yaml's test-time augmentation (4 transforms, rooms voted)."""
    from questmaps.config import load_config
    from questmaps.segment.tta import TTASegmenter

    tta = TTASegmenter.from_config(segmenter, load_config().segmenter.tta)
    seg = benchmark.pedantic(tta.segment, args=(grid_house(),), rounds=5, warmup_rounds=1)
    assert "test-time augmentation" in seg.notes[0]


@pytest.mark.parametrize("how", ["as scanned", "turned", "turned, tta"])
def test_compact_inference_on_a_turned_house(benchmark, segmenter, how):
    """The house turned by 30 degrees (a larger grid): as scanned (the baseline), and turned onto its
    walls' axes first (params.yaml ``segmenter.align``), without and with test-time augmentation."""
    from questmaps.config import load_config
    from questmaps.segment.align import AlignedSegmenter
    from questmaps.segment.tta import TTASegmenter

    section = load_config().segmenter
    seg = segmenter
    if how != "as scanned":
        inner = TTASegmenter.from_config(segmenter, section.tta) if "tta" in how else segmenter
        seg = AlignedSegmenter.from_config(inner, section.align)
    out = benchmark.pedantic(seg.segment, args=(grid_house(turn_deg=30.0),), rounds=5, warmup_rounds=1)
    assert (how == "as scanned") != any("onto the walls' axes" in n for n in out.notes)
