"""Test-time augmentation for the Mask R-CNN segmenter: the eight flips and quarter turns, voted.

A top-down raster has no preferred orientation, and training already shows the network every
mirror and quarter turn. At inference each of the chosen dihedral transforms of the raster
channels goes through the network, all in one batch (``MaskRCNNSegmenter.detect_many``); every
detection's mask probabilities are mapped back to the raster grid by the inverse transform. Detections of one
class from all passes are then grouped greedily, best score first: a detection joins the group
whose leading mask it overlaps with IoU above ``group_iou``, taking at most one detection per pass
(the best). A group becomes one instance whose mask probability is the mean of its members' and
whose score is the sum of its members' scores over the number of passes (a pass that did not
find it counts as score 0), so an instance only some orientations find is demoted rather than
kept at its best score. The result goes through the same post-processing as a
single pass (score and mask thresholds, disjoint rooms, polygons, linked transitions).

Only the classes in ``classes`` are voted; the others are taken from the untransformed pass.
Measured on the validation houses (``python benchmarks/tta_choice.py``; AP over every detection,
F1 at the operating threshold 0.5) with the compact model of 60 epochs on 220 houses: plain room /
doorway AP 0.887 / 0.702, F1 0.896 / 0.735; four transforms, rooms voted 0.896 / 0.702, F1 0.936 /
0.735; all eight, both classes voted 0.906 / 0.802, F1 0.937 / 0.744 (then params.yaml's setting). With
the shipped model (28 epochs on 520 houses): plain 0.884 / 0.711, F1 0.903 / 0.779; four 0.896 /
0.711, F1 0.930 / 0.779; all eight 0.906 / 0.803, F1 0.930 / 0.800. With the first, weaker model
of 45 epochs on 70 houses, voting doorways had lowered doorway AP (0.452 -> 0.400 at the
operating threshold): a doorway is a few pixels thick, and a weak network's passes disagree on
it. With each level turned onto its walls' axes first (``questmaps.segment.align``), plain room /
doorway AP 0.966 / 0.842 becomes 0.958 / 0.885 with all eight and 0.957 / 0.882 with the four
quarter turns (F1 0.968 / 0.855), at half the passes: params.yaml now runs those four
(``benchmarks/align_choice.py``). Doorways gain, rooms lose a little.

Candidates are collected down to ``candidate_score`` (below the final threshold), so an instance
found with a moderate score in most passes can still pass the final threshold; the voted
instances are then kept down to the base segmenter's ``score_threshold``. Whether this helps,
and by how much it slows inference, is measured: ``dvc repro evaluate_segmenter`` (params.yaml
``segmenter.tta``) and ``make bench``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from questmaps.config import TTAConfig
from questmaps.errors import InputError
from questmaps.raster.grid import Raster
from questmaps.segment.align import segment_detected
from questmaps.segment.maskrcnn.crops import (
    CroppedProbs,
    as_cropped,
    binary_windows,
    dihedral_box,
    mask_boxes,
    pair_iou,
)
from questmaps.segment.maskrcnn.predict import Detections, MaskRCNNSegmenter
from questmaps.segment.maskrcnn.spec import ROOM_CLASS, TRANSITION_CLASS
from questmaps.segment.types import Segmentation

CLASS_IDS = {"room": ROOM_CLASS, "transition": TRANSITION_CLASS}
# (k quarter turns, then mirror left-right) for the eight symmetries of the square.
DIHEDRAL = {
    "identity": (0, False), "rot90": (1, False), "rot180": (2, False), "rot270": (3, False),
    "flip": (0, True), "flip_rot90": (1, True), "flip_rot180": (2, True), "flip_rot270": (3, True),
}


def forward(a: np.ndarray, name: str) -> np.ndarray:
    """Transform the last two axes (rows, columns) of ``a`` by the dihedral element ``name``."""
    k, mirror = DIHEDRAL[name]
    out = np.rot90(a, k, axes=(-2, -1))
    return np.flip(out, axis=-1) if mirror else out


def inverse(a: np.ndarray, name: str) -> np.ndarray:
    """Undo :func:`forward` on the last two axes."""
    k, mirror = DIHEDRAL[name]
    out = np.flip(a, axis=-1) if mirror else a
    return np.rot90(out, -k, axes=(-2, -1))


def _select(d: Detections, keep: np.ndarray) -> Detections:
    return Detections(d.labels[keep], d.scores[keep], d.probs[keep], d.boxes[keep])


def _concat(parts: list[Detections], shape: tuple[int, int]) -> Detections:
    parts = [p for p in parts if len(p.labels)]
    if not parts:
        return Detections(np.zeros(0, np.int64), np.zeros(0, np.float32), CroppedProbs.empty(shape),
                          np.zeros((0, 4), np.float32))
    return Detections(np.concatenate([p.labels for p in parts]), np.concatenate([p.scores for p in parts]),
                      CroppedProbs.concatenate([p.probs for p in parts], shape),
                      np.concatenate([p.boxes for p in parts]))


def inverse_cropped(probs: CroppedProbs, name: str, shape: tuple[int, int]) -> CroppedProbs:
    """:func:`inverse` of maps held as windows: each window undone and moved to where it lands on
    the grid of ``shape`` (the untransformed one)."""
    k, mirror = DIHEDRAL[name]
    origins, values = [], []
    for i, v in enumerate(probs.values):
        (r0, _, c0, _), got = dihedral_box(probs.window(i), probs.grid_shape, -k, mirror)
        origins.append((r0, c0))
        values.append(np.ascontiguousarray(inverse(v, name)))
    if len(probs) and got != tuple(shape):
        raise ValueError(f"the transform {name} of a {probs.grid_shape} grid is {got}, not {shape}")
    return CroppedProbs(shape, origins, values)


def vote(passes: list[Detections], *, mask_threshold: float = 0.5, group_iou: float = 0.5) -> Detections:
    """Merge the detections of several passes on one grid into one set (see the module docstring)."""
    if not passes:
        raise ValueError("vote needs at least one pass")
    return _vote(passes, [np.ones(len(p.labels), bool) for p in passes], mask_threshold=mask_threshold,
                 group_iou=group_iou)


def _vote(passes: list[Detections], chosen: list[np.ndarray], *, mask_threshold: float,
          group_iou: float) -> Detections:
    """:func:`vote` of the detections ``chosen`` (bool (N_k,) per pass), read from the passes
    where they lie: no copy of every pass's full-raster masks is made."""
    n = len(passes)
    shape = tuple(passes[0].probs.shape[1:])
    sel = [np.flatnonzero(c) for c in chosen]
    labels = np.concatenate([p.labels[s] for p, s in zip(passes, sel)]).astype(np.int64)
    scores = np.concatenate([p.scores[s] for p, s in zip(passes, sel)]).astype(np.float32)
    if not len(labels):
        return Detections(labels, scores, CroppedProbs.empty(shape), np.zeros((0, 4), np.float32))
    # the chosen detections' maps as windows, in pass order; IoUs on their cells above the threshold
    probs = CroppedProbs.concatenate([as_cropped(p.probs)[s] for p, s in zip(passes, sel)], shape)
    which = np.concatenate([np.full(len(s), k) for k, s in enumerate(sel)])
    wins, box, area = binary_windows(probs, mask_threshold)
    groups: list[tuple[int, np.ndarray]] = []
    for cls in np.unique(labels):
        idx = np.where(labels == cls)[0]
        idx = idx[np.argsort(-scores[idx], kind="stable")]
        iou = pair_iou(wins, box, area, idx)
        taken = np.zeros(len(idx), bool)
        for a in range(len(idx)):
            if taken[a]:
                continue
            members = [a]
            taken[a] = True
            seen = {int(which[idx[a]])}
            for b in range(a + 1, len(idx)):
                if taken[b] or int(which[idx[b]]) in seen or iou[a, b] <= group_iou:
                    continue
                members.append(b)
                seen.add(int(which[idx[b]]))
                taken[b] = True
            groups.append((int(cls), idx[members]))
    origins, values = [], []
    for _, rows in groups:
        # the mean of the members' probabilities, summed in score order as a stacked array, over
        # the box that holds all of their windows (zero elsewhere)
        rows = [int(r) for r in rows]
        wins_of = [probs.window(r) for r in rows]
        filled = [w for r, w in zip(rows, wins_of) if probs.values[r].size] or [(0, 0, 0, 0)]
        r0, c0 = min(w[0] for w in filled), min(w[2] for w in filled)
        r1, c1 = max(w[1] for w in filled), max(w[3] for w in filled)
        stack = np.zeros((len(rows), r1 - r0, c1 - c0), np.float32)
        for j, (a0, a1, b0, b1) in enumerate(wins_of):
            if probs.values[rows[j]].size:
                stack[j, a0 - r0:a1 - r0, b0 - c0:b1 - c0] = probs.values[rows[j]]
        origins.append((r0, c0))
        values.append(stack.mean(0))
    out_p = CroppedProbs(shape, origins, values)
    out_l = np.asarray([cls for cls, _ in groups], np.int64)
    out_s = np.asarray([float(scores[rows].sum() / n) for _, rows in groups], np.float32)
    return Detections(out_l, out_s, out_p, mask_boxes(out_p, mask_threshold))


@dataclass
class TTASegmenter:
    """A :class:`MaskRCNNSegmenter` run on several dihedral transforms of each raster, voted.

    transforms: names of :data:`DIHEDRAL`; ``identity`` is always run (first), since the classes
    that are not voted come from it. classes: the classes voted ("room", "transition").
    candidate_score: detections kept from each pass before voting (the final threshold is the
    base segmenter's ``score_threshold``); group_iou: mask IoU above which two detections of one
    class are the same instance.
    """

    base: MaskRCNNSegmenter
    transforms: tuple[str, ...] = tuple(DIHEDRAL)
    classes: tuple[str, ...] = ("room", "transition")
    candidate_score: float = 0.3
    group_iou: float = 0.5

    def __post_init__(self) -> None:
        unknown = [t for t in self.transforms if t not in DIHEDRAL]
        if unknown or not self.transforms:
            raise InputError(f"unknown test-time transforms {unknown} (known: {', '.join(DIHEDRAL)})")
        bad = [c for c in self.classes if c not in CLASS_IDS]
        if bad:
            raise InputError(f"unknown classes to vote {bad} (known: room, transition)")
        if not 0 < self.group_iou < 1 or not 0 <= self.candidate_score <= 1:
            raise InputError(f"group_iou must be in (0, 1) and candidate_score in [0, 1], got "
                             f"{self.group_iou}, {self.candidate_score}")
        self.transforms = ("identity",) + tuple(t for t in dict.fromkeys(self.transforms) if t != "identity")
        self.classes = tuple(self.classes)

    @classmethod
    def from_config(cls, base: MaskRCNNSegmenter, config: TTAConfig) -> TTASegmenter:
        """From the config's ``segmenter.tta`` (its ``enabled`` switch is the caller's business)."""
        return cls(base, transforms=tuple(config.transforms), classes=tuple(config.classes),
                   candidate_score=config.candidate_score, group_iou=config.group_iou)

    @property
    def name(self) -> str:
        return f"{self.base.name}+tta{len(self.transforms)}"

    def describe_parts(self) -> list[str]:
        return self.base.describe_parts() + [f"test-time augmentation x{len(self.transforms)}"]

    def describe(self) -> str:
        return f"maskrcnn ({', '.join(self.describe_parts())})"

    def segment(self, raster: Raster) -> Segmentation:
        def detect(channels: np.ndarray, cell: float) -> tuple[Detections, list[str]]:
            det, note = self.detect(channels, cell=cell)
            return det, [note]

        # nothing observed or bad values: the base segmenter's own message (no transform sees more)
        return segment_detected(self.base, raster, method=self.name, detect=detect)

    def _one_by_one(self, arrays: list[np.ndarray], cell: float, thresholds: list[float]):
        """(detections, note) of each array from a base without ``detect_many``, at its threshold."""
        base, keep = self.base, self.base.score_threshold
        try:
            for a, thr in zip(arrays, thresholds):
                base.score_threshold = thr
                yield base.detect(a, cell=cell)
        finally:
            base.score_threshold = keep

    def detect(self, channels: np.ndarray, *, cell: float) -> tuple[Detections, str]:
        """The voted detections of float32 (C, H, W) channels (as ``MaskRCNNSegmenter.detect``)."""
        base = self.base
        shape = channels.shape[1:]
        keep = base.score_threshold
        passes, note = [], ""
        # Voting sees only candidates, so a pass pastes (full-raster masks: the costly part, in
        # time and memory) only those; the identity pass goes down to the final threshold where
        # that is lower and some class is not voted, since those classes keep its low-score
        # detections (AP ranks them).
        # A class the network does not return (its ``labels``) is neither voted nor kept unvoted.
        labels = getattr(base, "labels", None)
        present = [n for n, c in CLASS_IDS.items() if labels is None or c in labels]
        unvoted = any(n not in self.classes for n in present)
        thresholds = {t: self.candidate_score for t in self.transforms}
        if unvoted:
            thresholds["identity"] = min(keep, self.candidate_score)
        arrays = [np.ascontiguousarray(forward(channels, t)) for t in self.transforms]
        if callable(getattr(base, "detect_many", None)):  # all turns through the network together
            results = base.detect_many(arrays, cell=cell, score_thresholds=[thresholds[t] for t in self.transforms])
        else:
            results = self._one_by_one(arrays, cell, [thresholds[t] for t in self.transforms])
        for t, (det, n) in zip(self.transforms, results):
            note = note or n
            probs = inverse_cropped(as_cropped(det.probs), t, shape) if len(det.labels) else \
                CroppedProbs.empty(shape)
            passes.append(Detections(det.labels, det.scores, probs, np.zeros((len(det.labels), 4), np.float32)))
            del det
        if not unvoted:  # one vote over every class: grouped per class, out in class order as below
            ids = list(CLASS_IDS.values())
            chosen = [np.isin(p.labels, ids) & (p.scores >= self.candidate_score) for p in passes]
            merged = _vote(passes, chosen, mask_threshold=base.mask_threshold, group_iou=self.group_iou)
        else:
            parts = []
            for name, cls in CLASS_IDS.items():
                if name in self.classes:
                    chosen = [(p.labels == cls) & (p.scores >= self.candidate_score) for p in passes]
                    parts.append(_vote(passes, chosen, mask_threshold=base.mask_threshold,
                                       group_iou=self.group_iou))
                else:
                    parts.append(_select(passes[0], (passes[0].labels == cls) & (passes[0].scores >= keep)))
            merged = _concat(parts, shape)
        voted = " and ".join(self.classes) or "nothing"
        return merged, f"{note}; test-time augmentation: {len(self.transforms)} transforms, {voted} voted"
