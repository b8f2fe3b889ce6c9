"""Tile de-duplication of Mask R-CNN detections: the cropped, box-filtered IoU gives exactly what
the full-raster pairwise IoU gives."""

from __future__ import annotations

import numpy as np
import pytest

from questmaps.segment.maskrcnn.predict import Detections, _merge_duplicates


def _reference(d: Detections, thr: float, iou: float = 0.5) -> list[int]:
    """The plain greedy pairwise mask IoU over full rasters (the definition)."""
    binm = d.probs > thr
    keep: list[int] = []
    for i in np.argsort(-d.scores, kind="stable"):
        dup = False
        for j in keep:
            if d.labels[j] != d.labels[i]:
                continue
            inter = np.logical_and(binm[i], binm[j]).sum()
            union = np.logical_or(binm[i], binm[j]).sum()
            if union and inter / union > iou:
                dup = True
                break
        if not dup:
            keep.append(int(i))
    return keep


def _detections(rng: np.random.Generator, n: int, h: int = 60, w: int = 80) -> Detections:
    """Rectangles, many of them shifted copies of each other (tile duplicates), some empty."""
    probs = np.zeros((n, h, w), np.float32)
    base = [(rng.integers(0, h - 10), rng.integers(0, w - 10), rng.integers(4, 25), rng.integers(4, 25))
            for _ in range(max(1, n // 3))]
    for k in range(n):
        y, x, hh, ww = base[rng.integers(len(base))]
        dy, dx = rng.integers(-3, 4, 2)
        y0, x0 = np.clip([y + dy, x + dx], 0, [h - 1, w - 1])
        if rng.random() < 0.1:
            continue  # an empty mask
        probs[k, y0 : y0 + hh, x0 : x0 + ww] = rng.uniform(0.3, 1.0, (min(hh, h - y0), min(ww, w - x0)))
    scores = rng.permutation(n).astype(np.float32) / n + 0.01
    labels = rng.integers(1, 3, n)
    return Detections(labels, scores, probs, np.zeros((n, 4), np.float32))


@pytest.mark.parametrize("seed", range(8))
def test_same_as_full_raster_iou(seed):
    d = _detections(np.random.default_rng(seed), 40)
    got = _merge_duplicates(d, 0.5)
    want = _reference(d, 0.5)
    assert got.scores.tolist() == d.scores[want].tolist()
    assert len(want) < len(d.scores)  # the fixture does hold duplicates
    assert np.array_equal(got.probs, d.probs[want]) and np.array_equal(got.labels, d.labels[want])


def test_empty_and_all_empty_masks():
    empty = Detections(np.zeros(0, np.int64), np.zeros(0, np.float32), np.zeros((0, 5, 5), np.float32),
                       np.zeros((0, 4), np.float32))
    assert len(_merge_duplicates(empty, 0.5).scores) == 0
    blank = Detections(np.array([1, 1]), np.array([0.9, 0.8], np.float32), np.zeros((2, 5, 5), np.float32),
                       np.zeros((2, 4), np.float32))
    assert len(_merge_duplicates(blank, 0.5).scores) == 2  # empty masks are never duplicates


@pytest.mark.parametrize("seed", range(6))
def test_pasted_windows_keep_what_full_rasters_keep(seed):
    """Detections given as the windows they were pasted into (tiled rasters) keep the same ones,
    in the same order, as their full rasters do."""
    from questmaps.segment.maskrcnn.predict import _unique_windows

    rng = np.random.default_rng(100 + seed)
    d = _detections(rng, 40)
    windows = []
    for p in d.probs:
        if rng.random() < 0.1:
            windows.append(None)  # a box that covers no cell: a zero mask
            continue
        r0, c0 = rng.integers(0, 10, 2)
        r1, c1 = p.shape[0] - rng.integers(0, 10), p.shape[1] - rng.integers(0, 10)
        p[:r0], p[r1:], p[:, :c0], p[:, c1:] = 0, 0, 0, 0  # nothing outside the pasted window
        windows.append((int(r0), int(r1), int(c0), int(c1), p[r0:r1, c0:c1].copy()))
    for k, w in enumerate(windows):
        if w is None:
            d.probs[k] = 0
    got = _unique_windows(windows, d.labels, d.scores, 0.5)
    want = _merge_duplicates(d, 0.5)
    assert got.tolist() == _reference(d, 0.5)
    assert np.array_equal(d.scores[got], want.scores) and np.array_equal(d.labels[got], want.labels)
    assert len(_unique_windows([], np.zeros(0, np.int64), np.zeros(0, np.float32), 0.5)) == 0
