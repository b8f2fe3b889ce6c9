"""End-to-end map quality (the paper's Table III): labelled room mAP@0.5.

A predicted room counts as a true positive when its mask overlaps a ground-truth room with
IoU >= 0.5 **and** carries that room's label. Each room type is a COCO category: AP@0.5 per type
(pycocotools, detections ranked by confidence across all levels), mAP = the mean over the types
that have ground truth. A predicted room's confidence is its segmentation score times its
label's probability, so a confidently segmented but doubtfully labelled room ranks low.

Rooms whose ground-truth label is ``"unlabeled"`` are not scored (neither GT nor prediction over
them counts): they carry no class to find.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pycocotools import mask as mask_utils

from questmaps.label.room_types import ROOM_LABELS
from questmaps.metrics.segmentation import coco_eval_ap50, mask_iou, mask_rle

UNSCORED = ("unlabeled", "unknown")


@dataclass
class LabelledLevel:
    """One scene level: GT room masks with labels, predicted room masks with labels and
    confidences (all bool (H, W) on one grid)."""

    shape: tuple[int, int]
    gt_masks: list[np.ndarray] = field(default_factory=list)
    gt_labels: list[str] = field(default_factory=list)
    pred_masks: list[np.ndarray] = field(default_factory=list)
    pred_labels: list[str] = field(default_factory=list)
    pred_scores: list[float] = field(default_factory=list)
    scene_id: str = ""
    level: int = 0


def _ignore_unlabeled(lv: LabelledLevel) -> tuple[list[int], list[int]]:
    """Indices of the GT rooms and predictions that are scored: GT rooms with a class, and
    predictions not matched (IoU >= 0.5) to a GT room without one."""
    gt_keep = [i for i, lab in enumerate(lv.gt_labels) if lab not in UNSCORED]
    unl = [m for m, lab in zip(lv.gt_masks, lv.gt_labels) if lab in UNSCORED]
    pred_keep = list(range(len(lv.pred_masks)))
    if unl and lv.pred_masks:
        iou = mask_iou(lv.pred_masks, unl)
        pred_keep = [i for i in pred_keep if iou[i].max() < 0.5]
    return gt_keep, [i for i in pred_keep if lv.pred_labels[i] not in UNSCORED]


def labelled_map50(levels: list[LabelledLevel], *, labels: tuple[str, ...] = ROOM_LABELS) -> dict:
    """mAP@0.5 over room types (see the module doc) and per-type AP.

    Returns ``{"map50": float | None, "per_class": {label: AP}, "n_levels", "n_gt", "n_pred",
    "n_classes"}``; per_class lists the types with ground truth; map50 is None without any.
    """
    cats = {lab: i + 1 for i, lab in enumerate(labels)}
    images, gt_anns, dt_anns = [], [], []
    max_dets = 1
    for img_id, lv in enumerate(levels, start=1):
        h, w = lv.shape
        images.append({"id": img_id, "height": h, "width": w})
        gi, pi = _ignore_unlabeled(lv)
        for i in gi:
            if lv.gt_labels[i] not in cats or not lv.gt_masks[i].any():
                continue
            rle = mask_rle(lv.gt_masks[i])
            gt_anns.append({"id": len(gt_anns) + 1, "image_id": img_id, "category_id": cats[lv.gt_labels[i]],
                            "segmentation": rle, "area": float(lv.gt_masks[i].sum()),
                            "bbox": [float(v) for v in mask_utils.toBbox(rle)], "iscrowd": 0})
        n = 0
        for i in pi:
            if lv.pred_labels[i] not in cats or not lv.pred_masks[i].any():
                continue
            dt_anns.append({"image_id": img_id, "category_id": cats[lv.pred_labels[i]],
                            "segmentation": mask_rle(lv.pred_masks[i]), "score": float(lv.pred_scores[i])})
            n += 1
        max_dets = max(max_dets, n)
    aps = coco_eval_ap50(images, gt_anns, dt_anns, categories=cats, max_dets=max_dets)
    per_class = {k: v for k, v in aps.items() if v is not None}
    return {
        "map50": float(np.mean(list(per_class.values()))) if per_class else None,
        "per_class": {k: round(v, 4) for k, v in per_class.items()},
        "n_levels": len(levels),
        "n_gt": len(gt_anns),
        "n_pred": len(dt_anns),
        "n_classes": len(per_class),
    }


def results_table(doc: dict) -> str:
    """The results as a Markdown table: one row per segmenter, one column per labeler x objects."""
    cols = sorted({(r["labeler"], r["objects"]) for r in doc["results"]})
    rows = sorted({r["segmenter"] for r in doc["results"]}, key=lambda s: (s == "gt", s))
    val = {(r["segmenter"], r["labeler"], r["objects"]): r["map50"] for r in doc["results"]}
    head = "| segmenter | " + " | ".join(f"{lab} ({obj} objects)" for lab, obj in cols) + " |"
    lines = [head, "|" + "---|" * (len(cols) + 1)]
    for s in rows:
        cells = [val.get((s, lab, obj)) for lab, obj in cols]
        lines.append(f"| {s} | " + " | ".join("-" if v is None else f"{100 * v:.1f}" for v in cells) + " |")
    return "\n".join(lines) + "\n"
