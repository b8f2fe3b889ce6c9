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

from questmaps.raster import GridSpec, Raster
from questmaps.segment.maskrcnn import build_maskrcnn, resolve_arch
from questmaps.segment.predict import MaskRCNNSegmenter, load_segmenter

SHIPPED = Path(__file__).resolve().parent.parent / "models" / "segmenter-compact-multi.pt"


def grid_house(rows: int = 3, cols: int = 4, room_m: float = 3.0, wall_m: float = 0.15, cell: float = 0.05) -> Raster:
    """rows x cols box rooms with a 0.9 m doorway (lintel above) in every inner wall; ~256 px square."""
    side_x, side_y = cols * (room_m + wall_m) + wall_m, rows * (room_m + wall_m) + wall_m
    pad = 0.5
    grid = GridSpec(-pad, -pad, cell, int((side_x + 2 * pad) / cell), int((side_y + 2 * pad) / cell))
    xs, ys = grid.cell_centers()
    xx, yy = np.meshgrid(xs, ys)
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
    from questmaps.params import load_section
    from questmaps.segment.tta import TTASegmenter

    tta = TTASegmenter.from_params(segmenter, load_section(None, "segmenter").get("tta") or {})
    seg = benchmark.pedantic(tta.segment, args=(grid_house(),), rounds=5, warmup_rounds=1)
    assert "test-time augmentation" in seg.notes[0]
