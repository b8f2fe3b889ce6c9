"""An object map against ground-truth objects: precision / recall at 3D IoU, captions, rooms.

Predicted and GT boxes are matched one-to-one by the Hungarian assignment on 3D IoU
(``questmaps.objects.boxes.box_iou_matrix``); a pair counts when its IoU reaches the threshold
(0.25, as ScanNet-style 3D detection benchmarks). On the matched pairs:

- caption accuracy: the predicted caption names the GT category: the category itself or one of
  the tagger's synonyms of it (``questmaps/data/tagger_captions.csv``), after an optional leading
  attribute word ("grey couch" names a sofa); a near miss ("bench" for a sofa) does not;
- association accuracy: the predicted object's room is the GT object's room (room ids compared
  through ``room_map`` when the rooms are predicted ones).

Recall is over all GT objects (the headline figure). ``recall_visible`` counts only the GT objects
the frames show at all (``visible_object_ids``: in at least one frame with ``min_px`` pixels of
depth, the frame-coverage convention of ConceptGraphs-style evaluations): what the mapping makes
of what it was shown, apart from what the walk never filmed.

Every function is pure and returns plain numbers.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from questmaps.objects.boxes import OrientedBox, box_iou_matrix
from questmaps.scene import ObjectGT

IOU_THRESHOLD = 0.25


def gt_boxes(objects: Sequence[ObjectGT]) -> list[OrientedBox]:
    return [OrientedBox.from_half_extents(o.center, o.rotation, o.half_extents) for o in objects]


def match_boxes(pred: Sequence[OrientedBox], gt: Sequence[OrientedBox], *,
                iou_threshold: float = IOU_THRESHOLD) -> tuple[np.ndarray, np.ndarray]:
    """(pairs int (k, 2) of [pred index, gt index], their IoU float (k,)): the one-to-one matching
    that maximises total IoU, pairs under ``iou_threshold`` dropped."""
    iou = box_iou_matrix(list(pred), list(gt))
    if iou.size == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    rows, cols = linear_sum_assignment(-iou)
    keep = iou[rows, cols] >= iou_threshold
    return np.stack([rows[keep], cols[keep]], 1).astype(np.int64), iou[rows[keep], cols[keep]]


def _words(text: str) -> str:
    return " ".join(text.lower().replace("_", " ").split())


def caption_names(caption: str, category: str) -> bool:
    """Whether ``caption`` names ``category`` (itself or a tagger synonym, maybe after one attribute)."""
    from questmaps.label.tagger import tagger_vocabulary

    vocab = tagger_vocabulary()
    cap, cat = _words(caption), _words(category)
    names = {cat} | {_words(s) for s in vocab.synonyms.get(category, ())}
    if cap in names:
        return True
    first, _, rest = cap.partition(" ")
    return bool(rest) and first in vocab.attributes and rest in names


def evaluate_object_map(
    pred_boxes: Sequence[OrientedBox],
    pred_captions: Sequence[str],
    gt_objects: Sequence[ObjectGT],
    *,
    pred_room_ids: Sequence[int] | None = None,
    room_map: Mapping[int, int] | None = None,
    iou_threshold: float = IOU_THRESHOLD,
    visible_ids: Collection[int] | None = None,
) -> dict[str, float]:
    """Precision, recall, F1 at ``iou_threshold``, mean IoU of the matches, caption accuracy and
    (with ``pred_room_ids``) association accuracy over the matched pairs.

    visible_ids: the object ids of the GT objects the frames show (``visible_object_ids``); with
    them, ``n_visible`` and ``recall_visible`` (matched visible objects over visible objects).

    room_map: predicted room id -> GT room id (predicted rooms); None compares ids as they are
    (objects assigned to the GT rooms). Ratios with nothing to count are NaN (e.g. precision of
    an empty map), so an empty case never passes for perfect.
    """
    if len(pred_captions) != len(pred_boxes):
        raise ValueError(f"{len(pred_boxes)} boxes but {len(pred_captions)} captions")
    pairs, ious = match_boxes(pred_boxes, gt_boxes(gt_objects), iou_threshold=iou_threshold)
    n_pred, n_gt, k = len(pred_boxes), len(gt_objects), len(pairs)
    nan = float("nan")
    precision = k / n_pred if n_pred else nan
    recall = k / n_gt if n_gt else nan
    f1 = 2 * precision * recall / (precision + recall) if n_pred and n_gt and k else (0.0 if n_pred and n_gt else nan)
    captions_ok = [caption_names(pred_captions[p], gt_objects[g].category) for p, g in pairs]
    out = {
        "n_pred": float(n_pred), "n_gt": float(n_gt), "matched": float(k),
        "precision": precision, "recall": recall, "f1": f1,
        "mean_iou": float(ious.mean()) if k else nan,
        "caption_accuracy": float(np.mean(captions_ok)) if k else nan,
    }
    if pred_room_ids is not None:
        rooms = list(pred_room_ids)
        mapped = [room_map.get(int(rooms[p]), -1) if room_map is not None else int(rooms[p]) for p, _ in pairs]
        out["association_accuracy"] = association_accuracy(mapped, [gt_objects[g].room_id for _, g in pairs])
    if visible_ids is not None:
        seen = {int(i) for i in visible_ids}
        n_vis = sum(o.object_id in seen for o in gt_objects)
        hit = sum(gt_objects[g].object_id in seen for _, g in pairs)
        out["n_visible"] = float(n_vis)
        out["recall_visible"] = hit / n_vis if n_vis else nan
    return out


def visible_object_ids(instance_depth: Iterable[tuple[np.ndarray, np.ndarray]], *,
                       min_px: int) -> set[int]:
    """Object ids shown by the frames: (instances uint16 (H, W) = object_id + 1, 0 none; depth
    float (H, W), NaN none) pairs, an object counting where one frame has ``min_px`` of its
    pixels with depth."""
    seen: set[int] = set()
    for inst, depth in instance_depth:
        ids = np.asarray(inst)[np.isfinite(np.asarray(depth))]
        counts = np.bincount(ids.astype(np.int64).ravel())
        seen.update(int(i) - 1 for i in np.flatnonzero(counts >= min_px) if i > 0)
    return seen


def association_accuracy(pred_room_ids: Sequence[int], gt_room_ids: Sequence[int]) -> float:
    """Share of objects whose room is the GT room (NaN for no objects)."""
    pred, gt = np.asarray(pred_room_ids), np.asarray(gt_room_ids)
    if pred.shape != gt.shape:
        raise ValueError(f"{len(pred)} predicted rooms but {len(gt)} GT rooms")
    return float(np.mean(pred == gt)) if len(pred) else float("nan")
