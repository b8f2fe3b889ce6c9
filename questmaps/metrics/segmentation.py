"""Room and transition segmentation metrics: COCO AP@0.5 (pycocotools) and RoomFormer-style P/R/F1.

Both metrics compare instance masks on one raster grid per scene level: ground truth as
``SceneMasks`` (built from GT polygons with ``gt_masks``), predictions as ``Segmentation``.
Rooms and transitions are scored as two separate categories.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from questmaps.raster.grid import GridSpec
from questmaps.scene import RoomGT, TransitionGT
from questmaps.segment.polygons import polygon_to_mask
from questmaps.segment.types import Segmentation

CATEGORIES: dict[str, int] = {"room": 1, "transition": 2}


@dataclass
class SceneMasks:
    """Ground-truth instance masks of one scene level.

    grid: the raster grid the masks live on (shape (H, W)).
    rooms / transitions: bool (H, W) masks, one per GT instance (empty ones are dropped).
    room_ids / transition_ids: the GT ids of those masks, in the same order.
    """

    grid: GridSpec
    rooms: list[np.ndarray] = field(default_factory=list)
    transitions: list[np.ndarray] = field(default_factory=list)
    room_ids: list[int] = field(default_factory=list)
    transition_ids: list[int] = field(default_factory=list)
    scene_id: str = ""
    level: int = 0


def gt_masks(
    rooms: list[RoomGT],
    transitions: list[TransitionGT],
    grid: GridSpec,
    *,
    level: int,
    scene_id: str = "",
) -> SceneMasks:
    """GT masks of ``level`` on ``grid``: cells whose centre lies inside each GT polygon.

    Instances of other levels, and polygons that cover no cell centre of the grid, are left out.
    """
    out = SceneMasks(grid=grid, scene_id=scene_id, level=level)
    for r in rooms:
        if r.level != level:
            continue
        m = polygon_to_mask(r.polygon, grid)
        if m.any():
            out.rooms.append(m)
            out.room_ids.append(r.room_id)
    for t in transitions:
        if t.level != level:
            continue
        m = polygon_to_mask(t.polygon, grid)
        if m.any():
            out.transitions.append(m)
            out.transition_ids.append(t.transition_id)
    return out


def _check_pairs(gt: list[SceneMasks], pred: list[Segmentation]) -> None:
    if len(gt) != len(pred):
        raise ValueError(f"{len(gt)} ground-truth scenes but {len(pred)} predictions")
    for g, p in zip(gt, pred):
        if g.grid.shape != p.grid.shape:
            raise ValueError(
                f"scene {g.scene_id!r}: prediction grid {p.grid.shape} differs from GT grid {g.grid.shape}"
            )


def mask_rle(mask: np.ndarray) -> dict:
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    rle["counts"] = rle["counts"].decode("ascii")
    return rle


def _instances(
    scene: SceneMasks | Segmentation, category: str
) -> tuple[list[np.ndarray], list[float]]:
    """Masks (and scores, 1.0 for GT) of one category."""
    if isinstance(scene, SceneMasks):
        masks = scene.rooms if category == "room" else scene.transitions
        return masks, [1.0] * len(masks)
    inst = scene.rooms if category == "room" else scene.transitions
    return [i.mask for i in inst], [float(i.score) for i in inst]


@dataclass
class LevelAnns:
    """One scene level as COCO sees it, without its masks: the image size and the GT and
    predicted instances as run-length encoded annotations (no ids yet). ``dt_anns`` hold every
    non-empty prediction with its ``score``. A few hundred full-size masks of a large floor take
    gigabytes; their encodings take kilobytes."""

    height: int
    width: int
    gt_anns: list[dict] = field(default_factory=list)
    dt_anns: list[dict] = field(default_factory=list)


def level_anns(g: SceneMasks, p: Segmentation) -> LevelAnns:
    """The :class:`LevelAnns` of one GT / prediction pair (same level, same grid)."""
    h, w = g.grid.shape
    out = LevelAnns(height=h, width=w)
    for cat, cat_id in CATEGORIES.items():
        masks, _ = _instances(g, cat)
        for m in masks:
            rle = mask_rle(m)
            out.gt_anns.append({"category_id": cat_id, "segmentation": rle, "area": float(m.sum()),
                                "bbox": [float(v) for v in mask_utils.toBbox(rle)], "iscrowd": 0})
        pmasks, scores = _instances(p, cat)
        for m, sc in zip(pmasks, scores):
            if m.any():
                out.dt_anns.append({"category_id": cat_id, "segmentation": mask_rle(m), "score": sc})
    return out


def coco_ap50_anns(levels: list[LevelAnns], *, min_score: float | None = None) -> dict:
    """:func:`coco_ap50` of levels already encoded (:func:`level_anns`); with ``min_score``, only
    the predictions scoring at least that count (as if the others had not been returned)."""
    images, gt_anns, dt_anns = [], [], []
    counts = {f"{c}_{k}": 0 for c in CATEGORIES for k in ("gt", "pred")}
    names = {i: n for n, i in CATEGORIES.items()}
    max_dets = 1
    for img_id, lv in enumerate(levels, start=1):
        images.append({"id": img_id, "height": lv.height, "width": lv.width})
        for a in lv.gt_anns:
            gt_anns.append({**a, "id": len(gt_anns) + 1, "image_id": img_id})
            counts[f"{names[a['category_id']]}_gt"] += 1
        dets = [a for a in lv.dt_anns if min_score is None or a["score"] >= min_score]
        for a in dets:
            dt_anns.append({**a, "image_id": img_id})
            counts[f"{names[a['category_id']]}_pred"] += 1
        max_dets = max(max_dets, len(dets))
    result: dict = {"n_images": len(images), **counts}
    aps = coco_eval_ap50(images, gt_anns, dt_anns, categories=CATEGORIES, max_dets=max_dets)
    for cat in CATEGORIES:
        result[f"{cat}_ap50"] = aps[cat]
    return result


def coco_ap50(gt: list[SceneMasks], pred: list[Segmentation]) -> dict:
    """COCO mask AP at IoU 0.5 for rooms and for transitions, by pycocotools' ``COCOeval``.

    gt[i] and pred[i] are the same scene level on the same grid; each is one COCO image.
    Detections are ranked by their ``score`` across all images, as COCO does; all detections of an
    image are used (maxDets is raised above the largest count) and there are no area ranges.

    Returns ``{"room_ap50": float | None, "transition_ap50": float | None, "n_images": int,
    "room_gt": int, "room_pred": int, "transition_gt": int, "transition_pred": int}``.
    An AP is None where the category has no GT instance at all (COCO's -1: undefined); it is 0.0
    where there is GT but no prediction.
    """
    _check_pairs(gt, pred)
    return coco_ap50_anns([level_anns(g, p) for g, p in zip(gt, pred)])


def coco_eval_ap50(images: list[dict], gt_anns: list[dict], dt_anns: list[dict], *,
                   categories: dict[str, int], max_dets: int) -> dict[str, float | None]:
    """COCO mask AP at IoU 0.5 per category (pycocotools' ``COCOeval``, no area ranges, every
    detection of an image used): ``{name: AP}``, None for a category without any GT instance,
    0.0 for one with GT but no detection. ``images`` / ``gt_anns`` / ``dt_anns`` are COCO dicts
    (RLE masks)."""
    have_gt = {a["category_id"] for a in gt_anns}
    out: dict[str, float | None] = {n: (0.0 if i in have_gt else None) for n, i in categories.items()}
    if not images or not dt_anns or not gt_anns:
        return out
    # pycocotools prints progress to stdout; keep library output quiet.
    with contextlib.redirect_stdout(io.StringIO()):
        coco_gt = COCO()
        coco_gt.dataset = {
            "images": images,
            "annotations": gt_anns,
            "categories": [{"id": i, "name": n} for n, i in categories.items()],
        }
        coco_gt.createIndex()
        coco_dt = coco_gt.loadRes(dt_anns)
        ev = COCOeval(coco_gt, coco_dt, iouType="segm")
        ev.params.iouThrs = np.array([0.5])
        ev.params.areaRng = [[0.0, 1e12]]
        ev.params.areaRngLbl = ["all"]
        ev.params.maxDets = [max(100, max_dets)]
        ev.evaluate()
        ev.accumulate()
    precision = ev.eval["precision"]  # (T=1, R=101 recall thresholds, K, A=1, M=1)
    names = {i: n for n, i in categories.items()}
    for k, cat_id in enumerate(ev.params.catIds):
        pr = precision[0, :, k, 0, 0]
        out[names[cat_id]] = None if (pr < 0).any() else float(pr.mean())
    return out


def mask_iou(a: list[np.ndarray], b: list[np.ndarray]) -> np.ndarray:
    """float64 (len(a), len(b)) IoU between two lists of bool (H, W) masks on one grid (0 where
    both are empty). By pycocotools on run-length encodings: memory grows with the masks'
    outlines, not with len(a) x len(b) x H x W (a large floor's few hundred detections)."""
    if not a or not b:
        return np.zeros((len(a), len(b)))
    ra = [mask_utils.encode(np.asfortranarray(m, dtype=np.uint8)) for m in a]
    rb = [mask_utils.encode(np.asfortranarray(m, dtype=np.uint8)) for m in b]
    iou = np.asarray(mask_utils.iou(ra, rb, [0] * len(rb)), dtype=np.float64)
    return iou.reshape(len(a), len(b))


def match_greedy(iou: np.ndarray, *, threshold: float = 0.5) -> list[tuple[int, int]]:
    """One-to-one (gt, pred) matches: pairs taken in order of decreasing IoU while IoU > threshold."""
    if iou.size == 0:
        return []
    gi, pi = np.nonzero(iou > threshold)
    order = np.argsort(-iou[gi, pi], kind="stable")
    used_g: set[int] = set()
    used_p: set[int] = set()
    matches = []
    for k in order:
        g, p = int(gi[k]), int(pi[k])
        if g in used_g or p in used_p:
            continue
        used_g.add(g)
        used_p.add(p)
        matches.append((g, p))
    return matches


def prf1(
    gt: list[SceneMasks],
    pred: list[Segmentation],
    *,
    iou: float = 0.5,
    average: Literal["scene", "micro"] = "scene",
) -> dict:
    """RoomFormer-style precision / recall / F1 for rooms and transitions at IoU > ``iou``.

    A prediction is a true positive when it is matched one-to-one to a GT instance with IoU above
    ``iou`` (greedy, largest IoU first). Scores are ignored.

    average="scene" follows RoomFormer's evaluator: precision and recall per scene (precision 0 for
    a scene with GT but no prediction), averaged over scenes, and F1 from the averaged P and R.
    Scenes without GT of a category are left out of that category's average (their recall is
    undefined). average="micro" pools TP / predictions / GT over all scenes instead.

    Returns ``{"room_precision", "room_recall", "room_f1", "room_tp", "transition_precision", ...}``;
    a value is None when undefined (no scene to average, or no GT at all).
    """
    _check_pairs(gt, pred)
    return prf1_counts([level_counts(g, p, iou=iou) for g, p in zip(gt, pred)], average=average)


def level_counts(g: SceneMasks, p: Segmentation, *, iou: float = 0.5) -> dict[str, tuple[int, int, int]]:
    """{category: (true positives, non-empty predictions, GT instances)} of one level, as
    :func:`prf1` counts them."""
    out = {}
    for cat in CATEGORIES:
        gm, _ = _instances(g, cat)
        pm = [m for m in _instances(p, cat)[0] if m.any()]
        out[cat] = (len(match_greedy(mask_iou(gm, pm), threshold=iou)), len(pm), len(gm))
    return out


def prf1_counts(levels: list[dict[str, tuple[int, int, int]]], *,
                average: Literal["scene", "micro"] = "scene") -> dict:
    """:func:`prf1` from each level's :func:`level_counts`."""
    if average not in ("scene", "micro"):
        raise ValueError(f"average must be 'scene' or 'micro', got {average!r}")
    out: dict = {}
    for cat in CATEGORIES:
        tp_sum = n_pred_sum = n_gt_sum = 0
        precs, recs = [], []
        for lv in levels:
            tp, n_pred, n_gt = lv[cat]
            tp_sum, n_pred_sum, n_gt_sum = tp_sum + tp, n_pred_sum + n_pred, n_gt_sum + n_gt
            if n_gt:
                precs.append(tp / n_pred if n_pred else 0.0)
                recs.append(tp / n_gt)
        if average == "scene":
            prec = float(np.mean(precs)) if precs else None
            rec = float(np.mean(recs)) if recs else None
        else:
            prec = tp_sum / n_pred_sum if n_pred_sum else (0.0 if n_gt_sum else None)
            rec = tp_sum / n_gt_sum if n_gt_sum else None
        if prec is None or rec is None:
            f1 = None
        else:
            f1 = 2 * prec * rec / (prec + rec) if prec + rec > 0 else 0.0
        out.update(
            {
                f"{cat}_precision": prec,
                f"{cat}_recall": rec,
                f"{cat}_f1": f1,
                f"{cat}_tp": tp_sum,
            }
        )
    return out


def segmentation_metrics(gt: list[SceneMasks], pred: list[Segmentation], *, iou: float = 0.5) -> dict:
    """``coco_ap50`` and ``prf1`` (scene-averaged) in one flat dict."""
    return {**coco_ap50(gt, pred), **prf1(gt, pred, iou=iou)}
