"""What inference needs of the Mask R-CNN besides the network, without importing torch: the
classes, the channel modes, and how a raster is scaled into the network's input."""

from __future__ import annotations

import cv2
import numpy as np

CLASSES = ("background", "room", "transition")
ROOM_CLASS = 1
TRANSITION_CLASS = 2
MODES = {"multi": 3, "single": 1}


def base_scale(shape: tuple[int, int], *, cell: float, image_size: int, max_cell_m: float) -> float:
    """Raster -> model scale factor (<= 1): fit ``image_size``, but keep model cells <= ``max_cell_m``."""
    fit = image_size / max(shape)
    if fit >= 1.0:
        return 1.0
    return max(fit, min(1.0, cell / max_cell_m))


def resize_channels(channels: np.ndarray, scale: float) -> tuple[np.ndarray, float, float]:
    """float32 (C, H, W) -> (C, h, w) by area averaging; returns the exact per-axis scales (sx, sy)."""
    _, h, w = channels.shape
    if scale >= 1.0:
        return channels.astype(np.float32, copy=False), 1.0, 1.0
    nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
    out = np.stack([cv2.resize(ch, (nw, nh), interpolation=cv2.INTER_AREA) for ch in channels])
    return out.astype(np.float32), nw / w, nh / h

TRAIN_HINT = (
    "train one with `questmaps train-segmenter --scenes data/scenes --out {path}` "
    "(or `dvc repro train_segmenter@multi`), or copy a trained checkpoint to {path}"
)
