"""Mask probabilities held as windows give what the full rasters give."""

import numpy as np
import pytest
from pycocotools import mask as mask_utils

from questmaps.segment.align import Turn
from questmaps.segment.maskrcnn.crops import (
    CroppedProbs,
    binary_windows,
    mask_boxes,
    pair_iou,
)
from questmaps.segment.maskrcnn.predict import Detections
from questmaps.segment.maskrcnn.spec import ROOM_CLASS, TRANSITION_CLASS
from questmaps.segment.polygons import resolve_overlaps
from questmaps.segment.tta import DIHEDRAL, forward, inverse, inverse_cropped, vote


def _maps(rng, n, shape, *, empty=()):
    h, w = shape
    out = np.zeros((n, h, w), np.float32)
    for i in range(n):
        if i in empty:
            continue
        r0, c0 = rng.integers(0, h - 4), rng.integers(0, w - 4)
        out[i, r0:r0 + rng.integers(1, 12), c0:c0 + rng.integers(1, 16)] = rng.random() * 0.8 + 0.2
        out[i] *= rng.random(shape) > 0.15
    return out


def test_a_dense_array_round_trips_and_reads_like_one():
    rng = np.random.default_rng(1)
    dense = _maps(rng, 5, (23, 31), empty=(2,))
    cp = CroppedProbs.from_dense(dense)
    assert cp.shape == dense.shape and len(cp) == 5
    assert np.array_equal(np.asarray(cp), dense)
    assert np.array_equal(cp[3], dense[3]) and np.array_equal(cp[-1], dense[-1])
    sub = cp[np.array([True, False, True, False, True])]
    assert np.array_equal(np.asarray(sub), dense[[0, 2, 4]])
    assert np.array_equal(cp.above(1, 0.5), dense[1] > 0.5)
    assert np.array_equal(mask_boxes(cp, 0.5), mask_boxes(dense, 0.5))
    joined = CroppedProbs.concatenate([cp[[0]], dense[3:]], (23, 31))
    assert np.array_equal(np.asarray(joined), dense[[0, 3, 4]])
    with pytest.raises(IndexError):
        cp[5]


@pytest.mark.parametrize("name", list(DIHEDRAL))
def test_undoing_a_transform_on_windows_is_undoing_it_on_the_rasters(name):
    rng = np.random.default_rng(2)
    dense = _maps(rng, 6, (19, 27), empty=(4,))
    turned = np.ascontiguousarray(forward(dense, name))
    back = inverse_cropped(CroppedProbs.from_dense(turned), name, (19, 27))
    assert np.array_equal(np.asarray(back), inverse(turned, name))


@pytest.mark.parametrize("angle", [33.9, -12.0, 71.0, 2.5])
def test_turning_a_window_back_resamples_what_the_whole_canvas_gives(angle):
    rng = np.random.default_rng(3)
    shape = (41, 57)
    seen = np.zeros(shape, bool)
    seen[3:36, 4:50] = True
    turn = Turn.onto_axes(seen, angle, margin=3)
    canvas = _maps(rng, 8, turn.shape)
    cp = CroppedProbs.from_dense(canvas)
    for i in range(len(cp)):
        origin, values = turn.backward_window(cp.values[i], cp.window(i), shape)
        got = np.asarray(CroppedProbs(shape, [origin], [values]))[0]
        # the same bilinear sampling; the window's own offsets may move a weight by a rounding step
        assert np.abs(got - turn.backward(canvas[i], shape)).max() <= 1e-6


def test_window_ious_are_the_full_mask_ious():
    rng = np.random.default_rng(4)
    dense = _maps(rng, 9, (30, 30), empty=(5,))
    dense[1] = dense[0] * (rng.random((30, 30)) > 0.3)  # overlapping pairs, too
    dense[6] = 0
    dense[6, 5:15, 5:15] = 0.9
    dense[7] = np.roll(dense[6], 2, axis=1)
    wins, box, area = binary_windows(CroppedProbs.from_dense(dense), 0.5)
    idx = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8])
    ours = pair_iou(wins, box, area, idx)
    rles = mask_utils.encode(np.asfortranarray((dense > 0.5).transpose(1, 2, 0), dtype=np.uint8))
    ref = np.asarray(mask_utils.iou(rles, rles, [0] * 9)).reshape(9, 9)
    off = ~np.eye(9, dtype=bool)
    assert np.array_equal(ours[off], ref[off])
    assert ours[0, 1] > 0.5 and ours[6, 7] > 0


def _reference_overlaps(masks, scores):
    stack = np.stack(masks).astype(bool)
    weight = np.where(stack, np.asarray(scores, np.float32)[:, None, None], -1.0)
    owner, covered = weight.argmax(0), stack.any(0)
    return [(owner == k) & covered for k in range(len(masks))]


def test_overlaps_go_to_the_highest_score_first_index_on_ties():
    rng = np.random.default_rng(5)
    masks = list(_maps(rng, 12, (25, 25), empty=(3,)) > 0.1)
    scores = [0.9, 0.5, 0.9, 0.7, 0.2, 0.5, 0.95, 0.1, 0.5, 0.6, 0.9, 0.3]
    for got, want in zip(resolve_overlaps(masks, scores), _reference_overlaps(masks, scores)):
        assert np.array_equal(got, want)


def _reference_vote(passes, thr=0.5, group_iou=0.5):
    """Voting on full rasters: pycocotools IoUs and the members' mean over the whole grid."""
    n = len(passes)
    labels = np.concatenate([p.labels for p in passes])
    scores = np.concatenate([p.scores for p in passes]).astype(np.float32)
    probs = np.concatenate([p.probs for p in passes])
    which = np.concatenate([np.full(len(p.labels), k) for k, p in enumerate(passes)])
    rles = mask_utils.encode(np.asfortranarray((probs > thr).transpose(1, 2, 0), dtype=np.uint8))
    out = []
    for cls in np.unique(labels):
        idx = np.where(labels == cls)[0]
        idx = idx[np.argsort(-scores[idx], kind="stable")]
        iou = np.asarray(mask_utils.iou([rles[i] for i in idx], [rles[i] for i in idx], [0] * len(idx)))
        iou = iou.reshape(len(idx), len(idx))
        taken = np.zeros(len(idx), bool)
        for a in range(len(idx)):
            if taken[a]:
                continue
            members, seen, taken[a] = [a], {which[idx[a]]}, True
            for b in range(a + 1, len(idx)):
                if not taken[b] and which[idx[b]] not in seen and iou[a, b] > group_iou:
                    members.append(b)
                    seen.add(which[idx[b]])
                    taken[b] = True
            rows = idx[members]
            out.append((int(cls), float(scores[rows].sum() / n), probs[rows].mean(0)))
    return out


def test_voting_on_windows_is_voting_on_rasters():
    rng = np.random.default_rng(6)
    base = _maps(rng, 6, (40, 44), empty=(2,))
    passes = []
    for k in range(4):
        jitter = np.stack([np.roll(m, int(rng.integers(-1, 2)), axis=int(rng.integers(0, 2))) for m in base])
        jitter *= (rng.random(jitter.shape) > 0.1) * rng.uniform(0.7, 1.0)
        keep = rng.random(6) > 0.2
        labels = np.where(np.arange(6) % 3 == 0, TRANSITION_CLASS, ROOM_CLASS)[keep]
        scores = rng.uniform(0.3, 1.0, 6).astype(np.float32)[keep]
        probs = jitter[keep].astype(np.float32)
        passes.append(Detections(labels, scores, probs if k % 2 else CroppedProbs.from_dense(probs),
                                 np.zeros((len(labels), 4), np.float32)))
    dense_passes = [Detections(p.labels, p.scores, np.asarray(p.probs), p.boxes) for p in passes]
    got = vote(passes)
    want = _reference_vote(dense_passes)
    assert len(got.labels) == len(want)
    for k, (cls, score, prob) in enumerate(want):
        assert got.labels[k] == cls and got.scores[k] == np.float32(score)
        assert np.array_equal(got.probs[k], prob)
    assert np.array_equal(got.boxes, mask_boxes(np.stack([w[2] for w in want]), 0.5))
