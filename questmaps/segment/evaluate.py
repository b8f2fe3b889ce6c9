"""Evaluate a segmenter on a folder of scenes: rasterise, segment, score, draw.

For each scene of the chosen split: every level is rasterised (``questmaps.raster.scenes``), the
segmenter runs on each level's raster, GT masks are drawn from the GT polygons on the same grid,
and the predictions are scored with COCO AP@0.5 and RoomFormer-style P/R/F1
(``questmaps.metrics.segmentation``).

With ``operating_threshold`` the segmenter is expected to return its low-score detections too
(e.g. a Mask R-CNN built with ``score_threshold`` 0.05): AP then ranks all of them, as COCO
does, while P/R/F1, the pictures, the per-kind recall and ``*_ap50_operating`` (AP of the kept
ones) use only the instances scoring at least ``operating_threshold`` -- the ones a map keeps.
Dropping low-score instances after the fact gives the same rooms as a segmenter run at that
threshold, since overlaps are resolved in favour of the higher score. The metrics JSON holds the overall numbers, the same numbers
per scene tag (wall style, footprint, open plan, closed doors, unscanned room, ceiling holes, ...),
per held-out style, the recall of GT transitions by kind (door open/closed, opening, stairs,
with/without lintel), and the transition scores restricted to the doorways the occupancy channels
can show (``visible_transitions``: see :func:`visible_transition_metrics`). With ``out_dir``, a
PNG per scene level and ``per_scene.csv`` are written.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from rich.progress import track

from questmaps.errors import InputError
from questmaps.io.atomic import atomic_path
from questmaps.io.scene_folder import is_scene_folder, read_scene
from questmaps.metrics.segmentation import (
    LevelAnns,
    SceneMasks,
    coco_ap50,
    coco_ap50_anns,
    gt_masks,
    level_anns,
    level_counts,
    mask_iou,
    match_greedy,
    prf1,
    prf1_counts,
)
from questmaps.raster.grid import Raster
from questmaps.scene import Scene
from questmaps.segment.polygons import link_transition
from questmaps.segment.types import Segmentation

SegmentFn = Callable[[Raster], Segmentation]

#: Mask R-CNN segmenters are evaluated with every detection down to this score (torchvision's
#: ``box_score_thresh``, the lowest the network reports): AP ranks them all, as COCO does, and
#: P/R/F1 use those at the operating threshold (params.yaml ``segmenter.score_threshold``).
AP_FLOOR = 0.05

#: Names the way the metrics are computed; written into every metrics JSON as ``protocol`` so that
#: figures measured another way (e.g. the model registry's champion, scored before AP ranked every
#: detection) are not compared with these as if they were the same measurement. Change it whenever
#: a change to this module or ``questmaps.metrics.segmentation`` moves the numbers.
PROTOCOL = "coco-ap50-ranked-detections/2"


def scene_tags(scene: Scene) -> list[str]:
    """Tags that group scenes for the per-style metrics, from the generator's ``scene.meta``.

    ``wall_style:<s>``, ``footprint:<f>``, ``building:<b>``, ``open_plan`` / ``no_open_plan``,
    ``closed_doors`` (any closed door in the GT), ``rotated``, ``two_storey``, ``unscanned_room``,
    ``ceiling_holes``. Scenes without generator metadata get only the GT-derived tags.
    """
    style = scene.meta.get("style", {}) or {}
    tags = []
    for key in ("wall_style", "footprint", "building"):
        if key in style:
            tags.append(f"{key}:{style[key]}")
    if "open_plan" in style:
        tags.append("open_plan" if float(style["open_plan"]) > 0 else "no_open_plan")
    if "rotation_deg" in style:
        rot = float(style["rotation_deg"]) % 90.0
        if min(rot, 90.0 - rot) > 1e-6:
            tags.append("rotated")
    if len(scene.levels) > 1:
        tags.append("two_storey")
    if any(t.kind == "door_closed" for t in scene.transitions):
        tags.append("closed_doors")
    if scene.meta.get("unscanned_rooms"):
        tags.append("unscanned_room")
    if scene.meta.get("ceiling_hole_discs"):
        tags.append("ceiling_holes")
    return tags


def scene_list(scenes_dir: Path, split: str | None) -> tuple[list[Path], dict[str, dict]]:
    """Scene folders to evaluate and, per scene id, its row of ``scenes.parquet`` (if any)."""
    if not scenes_dir.is_dir():
        raise InputError("scenes folder not found", scenes_dir)
    if is_scene_folder(scenes_dir):
        return [scenes_dir], {}
    table = scenes_dir / "scenes.parquet"
    if table.is_file():
        df = pd.read_parquet(table)
        if "scene_id" not in df.columns:
            raise InputError("scenes table has no scene_id column", table)
        if split is not None:
            if "split" not in df.columns:
                raise InputError(f"scenes table has no split column (asked for split {split!r})", table)
            df = df[df["split"] == split]
            if df.empty:
                raise InputError(f"no scene in split {split!r}", table)
        rows = {str(r["scene_id"]): r for r in df.to_dict("records")}
        folders = [scenes_dir / sid for sid in rows]
        missing = [f.name for f in folders if not is_scene_folder(f)]
        if missing:
            raise InputError(f"{len(missing)} scene folder(s) of the table are missing, e.g. {missing[0]}", table)
        return folders, rows
    folders = sorted(p for p in scenes_dir.iterdir() if is_scene_folder(p))
    if not folders:
        raise InputError("no scene folders (and no scenes.parquet) here", scenes_dir)
    return folders, {}


def _kind_found(g: SceneMasks, kept: Segmentation, kinds: list[str], *, iou: float) -> list[tuple[str, bool]]:
    """(kind tags, matched) of each GT transition of one level: matched one-to-one (IoU > iou) to
    a kept transition."""
    pm = [t.mask for t in kept.transitions if t.mask.any()]
    matched = {gi for gi, _ in match_greedy(mask_iou(g.transitions, pm), threshold=iou)}
    return [(tags, i in matched) for i, tags in enumerate(kinds)]


def _kind_recall(found: list[list[tuple[str, bool]]]) -> dict:
    """Share of GT transitions matched, per transition kind tag (from each level's :func:`_kind_found`)."""
    counts: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    for level in found:
        for tags, hit in level:
            for tag in tags.split(","):
                counts[tag][0] += int(hit)
                counts[tag][1] += 1
    return {k: {"recall": v[0] / v[1], "n_gt": v[1]} for k, v in sorted(counts.items())}


#: Transition kinds the occupancy slices cannot show: a closed door fills its doorway like the
#: wall around it in both slices, an opening without a lintel leaves no mark in either (two
#: hallway pieces, an open-plan living room and kitchen), a staircase is not a doorway.
HIDDEN_TRANSITIONS = ("door_closed", "no_lintel", "stairs")


def at_threshold(seg: Segmentation, threshold: float | None) -> Segmentation:
    """``seg`` with only the rooms and transitions scoring at least ``threshold`` (None: as is)."""
    if threshold is None:
        return seg
    return dataclasses.replace(seg, rooms=[r for r in seg.rooms if r.score >= threshold],
                               transitions=[t for t in seg.transitions if t.score >= threshold])


def visible_transition_metrics(gts: list[SceneMasks], preds: list[Segmentation], kinds: list[list[str]], *,
                               iou: float = 0.5, kept: list[Segmentation] | None = None) -> dict:
    """Transition AP@0.5 and P/R/F1 with the GT transitions of :data:`HIDDEN_TRANSITIONS` ignored.

    As COCO treats ignored ground truth: the hidden GT instances are removed, and so is every
    prediction matched (one-to-one, IoU > ``iou``, best first) to one of them rather than to a
    visible one; other predictions still count as false positives. kinds[i][j]: the comma-joined
    kind tags of GT transition j of level i (as ``evaluate_segmenter`` builds them). AP ranks
    ``preds``; P/R/F1 use ``kept`` (default: ``preds``).
    """
    kept = preds if kept is None else kept
    g2: list[SceneMasks] = []
    p2: list[Segmentation] = []
    k2: list[Segmentation] = []
    n_hidden = 0
    for g, p, q, ks in zip(gts, preds, kept, kinds):
        g1, p1, q1, n = _visible_level(g, p, q, ks, iou=iou)
        g2.append(g1)
        p2.append(p1)
        k2.append(q1)
        n_hidden += n
    ap = coco_ap50(g2, p2)
    f = prf1(g2, k2, iou=iou)
    return {"ignored_kinds": list(HIDDEN_TRANSITIONS), "n_ignored_gt": n_hidden,
            **{k: v for k, v in {**ap, **f}.items() if k.startswith("transition")}}


def _visible_level(g: SceneMasks, p: Segmentation, q: Segmentation, kinds: list[str], *,
                   iou: float) -> tuple[SceneMasks, Segmentation, Segmentation, int]:
    """One level as :func:`visible_transition_metrics` scores it: the GT without its hidden
    transitions, the ranked and the kept predictions without those matched to one, rooms left
    out (only transitions are scored); and how many GT transitions were hidden."""
    hidden = [any(tag in HIDDEN_TRANSITIONS for tag in k.split(",")) for k in kinds]
    keep_g = [i for i, h in enumerate(hidden) if not h]
    g2 = dataclasses.replace(g, rooms=[], room_ids=[], transitions=[g.transitions[i] for i in keep_g],
                             transition_ids=[g.transition_ids[i] for i in keep_g])
    out = []
    for seg in (p, q):
        pm = [t.mask for t in seg.transitions]
        matched = dict((pi, gi) for gi, pi in match_greedy(mask_iou(g.transitions, pm), threshold=iou))
        out.append(dataclasses.replace(seg, rooms=[], transitions=[
            t for pi, t in enumerate(seg.transitions) if not (pi in matched and hidden[matched[pi]])]))
    return g2, out[0], out[1], sum(hidden)


def room_graph_edges(gt: SceneMasks, gt_pairs: list[tuple[int, int]], kept: Segmentation, *,
                     iou: float = 0.5) -> tuple[int, int, int]:
    """(true, predicted, ground-truth) room-graph edges of one level: the doorway links between
    rooms that were found, whatever the doorways' masks look like.

    Predicted rooms are matched to GT rooms one-to-one (IoU > ``iou``, best first). A predicted
    edge is a pair of matched rooms that a kept transition joins (its ``room_a``/``room_b``, or
    the two rooms its mask touches most); a GT edge is a pair of matched GT rooms that a GT
    doorway joins (``gt_pairs``: the level's non-stair transitions). Edges touching a room that
    was not found are left out of both: this scores the doorway inference, not the rooms. A route
    through doorways exists exactly where these edges do.
    """
    rooms = kept.rooms
    pairs = match_greedy(mask_iou(gt.rooms, [r.mask for r in rooms]), threshold=iou)
    to_gt = {rooms[pi].room_id: gt.room_ids[gi] for gi, pi in pairs}
    found = set(to_gt.values())
    truth = {frozenset(p) for p in gt_pairs if p[0] in found and p[1] in found and p[0] != p[1]}
    masks, ids = [r.mask for r in rooms], [r.room_id for r in rooms]
    pred = set()
    for t in kept.transitions:
        a, b = (t.room_a, t.room_b) if t.room_b is not None else link_transition(t.mask, masks, ids)
        if a in to_gt and b in to_gt and to_gt[a] != to_gt[b]:
            pred.add(frozenset((to_gt[a], to_gt[b])))
    return len(pred & truth), len(pred), len(truth)


def room_graph_metrics(edges: list[tuple[int, int, int]]) -> dict:
    """Precision / recall / F1 of the room-graph edges over levels, from each level's
    (true, predicted, ground-truth) edge counts (:func:`room_graph_edges`)."""
    tp = sum(e[0] for e in edges)
    n_pred = sum(e[1] for e in edges)
    n_gt = sum(e[2] for e in edges)
    p = tp / n_pred if n_pred else 0.0
    rec = tp / n_gt if n_gt else 0.0
    return {"precision": p, "recall": rec, "f1": 2 * p * rec / (p + rec) if p + rec else 0.0,
            "tp": tp, "n_pred": n_pred, "n_gt": n_gt}


def _round(d: object) -> object:
    if isinstance(d, dict):
        return {k: _round(v) for k, v in d.items()}
    if isinstance(d, float):
        return round(d, 5)
    return d


@dataclass
class LevelRecord:
    """One evaluated level, as the summary needs it, without its masks (a large floor's few
    hundred full-size masks would otherwise stay in memory until the end).

    anns: its GT and every returned instance, run-length encoded with their scores (AP ranks them
    all; the operating AP keeps those at or above ``threshold``); counts: the true positives,
    predictions and GT of the instances kept at the operating threshold
    (``questmaps.metrics.segmentation.level_counts``); visible_anns / visible_counts / n_hidden:
    the same with the hidden GT transitions ignored (:func:`visible_transition_metrics`);
    kind_found: (kind tags, matched) per GT transition (``"<kind>,lintel"`` or ``",no_lintel"``);
    graph: its room-graph edges (:func:`room_graph_edges`); method: the segmenter's description;
    scene: index of its scene in the evaluated list; tags: the scene's style tags; heldout: its
    held-out style or None; seconds: the segmenter's wall time; row: its line of ``per_scene.csv``."""

    anns: LevelAnns
    counts: dict
    visible_anns: LevelAnns
    visible_counts: dict
    n_hidden: int
    kind_found: list[tuple[str, bool]]
    graph: tuple[int, int, int]
    method: str
    scene: int
    tags: list[str]
    heldout: str | None
    seconds: float
    row: dict


def evaluate_level(fn: SegmentFn, raster, scene: Scene, *, scene_index: int, tags: list[str],
                   heldout: str | None, name: str, operating_threshold: float | None, iou: float,
                   failures: list[dict]) -> tuple[LevelRecord, SceneMasks, Segmentation]:
    """Segment one level of ``scene`` and score it against its GT (a refusal with InputError is an
    empty prediction, appended to ``failures``): its record, its GT masks and the kept prediction
    (for the pictures)."""
    gt = gt_masks(scene.rooms, scene.transitions, raster.grid, level=raster.level, scene_id=scene.scene_id)
    by_id = {t.transition_id: t for t in scene.transitions}
    kinds = [f"{by_id[i].kind},{'lintel' if by_id[i].has_lintel else 'no_lintel'}" for i in gt.transition_ids]
    t0 = time.perf_counter()
    try:
        pred = fn(raster)
    except InputError as exc:
        pred = Segmentation(grid=raster.grid, level=raster.level, method=name, notes=[str(exc)])
        failures.append({"scene_id": scene.scene_id, "level": raster.level, "error": str(exc)})
    seconds = time.perf_counter() - t0
    if pred.grid.shape != raster.grid.shape:
        raise InputError(
            f"{scene.scene_id} level {raster.level}: segmenter returned grid {pred.grid.shape}, "
            f"raster is {raster.grid.shape}"
        )
    kept = at_threshold(pred, operating_threshold)
    counts = level_counts(gt, kept, iou=iou)
    row = {
        "scene_id": scene.scene_id,
        "level": raster.level,
        "tags": " ".join(tags),
        "heldout_style": heldout or "",
        "room_gt": len(gt.rooms),
        "room_pred": len(kept.rooms),
        "room_tp": counts["room"][0],
        "transition_gt": len(gt.transitions),
        "transition_pred": len(kept.transitions),
        "transition_tp": counts["transition"][0],
        "seconds": round(seconds, 4),
        "notes": " | ".join(kept.notes),
    }
    pairs = [(t.room_a, t.room_b) for t in scene.transitions if t.level == raster.level and t.kind != "stairs"]
    g2, p2, k2, n_hidden = _visible_level(gt, pred, kept, kinds, iou=iou)
    rec = LevelRecord(
        anns=level_anns(gt, pred), counts=counts, visible_anns=level_anns(g2, p2),
        visible_counts=level_counts(g2, k2, iou=iou), n_hidden=n_hidden,
        kind_found=_kind_found(gt, kept, kinds, iou=iou), graph=room_graph_edges(gt, pairs, kept, iou=iou),
        method=pred.method, scene=scene_index, tags=tags, heldout=heldout, seconds=seconds, row=row,
    )
    return rec, gt, kept


def _scores(records: list[LevelRecord], *, operating_threshold: float | None = None) -> dict:
    """COCO AP@0.5 of every instance the levels returned and P/R/F1 of those kept; with
    ``operating_threshold``, also the AP of the kept ones as ``room_ap50_operating`` / ... and
    their count as ``room_pred_operating`` / ..."""
    anns = [r.anns for r in records]
    out = {**coco_ap50_anns(anns), **prf1_counts([r.counts for r in records])}
    if operating_threshold is not None:
        ap = coco_ap50_anns(anns, min_score=operating_threshold)
        out.update({f"{c}_ap50_operating": ap[f"{c}_ap50"] for c in ("room", "transition")})
        out.update({f"{c}_pred_operating": ap[f"{c}_pred"] for c in ("room", "transition")})
    return out


def summarize(records: list[LevelRecord], *, name: str, split: str | None, n_scenes: int,
              operating_threshold: float | None, iou: float, failures: list[dict]) -> dict:
    """The metrics dict of a set of evaluated levels (pure: writes nothing)."""
    seconds = [r.seconds for r in records]

    def subset(keep: Callable[[LevelRecord], bool]) -> dict:
        sel = [r for r in records if keep(r)]
        return {"n_scenes": len({r.scene for r in sel}), **_scores(sel)}

    metrics: dict = {
        "segmenter": name or (records[0].method if records else ""),
        # what ran, e.g. maskrcnn:compact:multi+tta8+align (test-time augmentation, turned levels)
        "method": next((r.method for r in records if r.method), ""),
        "split": split,
        "n_scenes": n_scenes,
        "n_levels": len(records),
        "operating_threshold": operating_threshold,
        "protocol": PROTOCOL,
        **_scores(records, operating_threshold=operating_threshold),
        "seconds_per_level": float(np.mean(seconds)) if seconds else None,
        "n_failed_levels": len(failures),
    }
    micro = prf1_counts([r.counts for r in records], average="micro")
    metrics.update({f"micro_{k}": v for k, v in micro.items() if not k.endswith("_tp")})
    all_tags = sorted({t for r in records for t in r.tags})
    metrics["per_style"] = {tag: subset(lambda r, tag=tag: tag in r.tags) for tag in all_tags}
    held_names = sorted({r.heldout for r in records if r.heldout})
    if held_names:
        metrics["heldout"] = {
            "in_distribution": subset(lambda r: r.heldout is None),
            **{h: subset(lambda r, h=h: r.heldout == h) for h in held_names},
        }
    metrics["transition_recall_by_kind"] = _kind_recall([r.kind_found for r in records])
    vis_ap = coco_ap50_anns([r.visible_anns for r in records])
    vis_f = prf1_counts([r.visible_counts for r in records])
    metrics["visible_transitions"] = {
        "ignored_kinds": list(HIDDEN_TRANSITIONS), "n_ignored_gt": sum(r.n_hidden for r in records),
        **{k: v for k, v in {**vis_ap, **vis_f}.items() if k.startswith("transition")}}
    metrics["room_graph"] = room_graph_metrics([r.graph for r in records])
    metrics["failures"] = failures
    return _round(metrics)


def evaluate_segmenter(
    *,
    scenes_dir: str | Path,
    out_metrics: str | Path,
    segmenter: object | None = None,
    segment_fn: SegmentFn | None = None,
    out_dir: str | Path | None = None,
    split: str | None = "test",
    raster_params: dict | None = None,
    max_scenes: int | None = None,
    iou: float = 0.5,
    name: str = "",
    operating_threshold: float | None = None,
    rasters_dir: str | Path | None = None,
) -> dict:
    """Score a segmenter on the scenes of ``split`` under ``scenes_dir``; write the metrics JSON.

    scenes_dir: a dataset folder (scene folders + ``scenes.parquet`` with ``split`` and
        ``heldout_style`` columns), a folder of scene folders (all used), or one scene folder.
    segmenter / segment_fn: an object with ``segment(raster) -> Segmentation`` or the function itself.
    out_metrics: the JSON file written (atomically). out_dir: PNGs + ``per_scene.csv`` (optional).
    split: the split to evaluate (None: every scene of the table).
    raster_params: keyword arguments of ``rasterize_scene`` (the ``raster`` section of params.yaml).
    max_scenes: evaluate only the first n scenes (quick checks).
    rasters_dir: the rasterize stage's output for ``scenes_dir``: levels are read from there, not
        rasterised again (``raster_params`` is then unused).
    operating_threshold: see the module docstring (None: every returned instance counts everywhere).

    A level the segmenter refuses with ``InputError`` (e.g. nothing observed) counts as an empty
    prediction and is listed under ``failures``. Returns the metrics dict that was written.
    """
    from questmaps.raster.scenes import attach_door_band, rasterize_scene, read_scene_rasters

    if (segmenter is None) == (segment_fn is None):
        raise ValueError("give exactly one of segmenter= or segment_fn=")
    fn: SegmentFn = segment_fn if segment_fn is not None else segmenter.segment  # type: ignore[union-attr]
    scenes_dir = Path(scenes_dir)
    folders, rows = scene_list(scenes_dir, split)
    if max_scenes is not None:
        folders = folders[:max_scenes]
    out_dir = Path(out_dir) if out_dir is not None else None

    records: list[LevelRecord] = []
    failures: list[dict] = []
    for si, folder in enumerate(track(folders, description="evaluating segmenter")):
        scene = read_scene(folder)
        row = rows.get(scene.scene_id, {})
        tags = scene_tags(scene)
        held = bool(row.get("heldout_style", False))
        heldout = str(row.get("heldout_style_name") or "heldout") if held else None
        rasters = (attach_door_band(read_scene_rasters(rasters_dir, scene.scene_id), scene.points)
                   if rasters_dir is not None else rasterize_scene(scene, **(raster_params or {})))
        for raster in rasters:
            rec, gt, pred = evaluate_level(fn, raster, scene, scene_index=si, tags=tags, heldout=heldout,
                                           name=name, operating_threshold=operating_threshold, iou=iou,
                                           failures=failures)
            records.append(rec)
            if out_dir is not None:
                from questmaps.viz.segmentation import plot_segmentation

                r = rec.row
                title = (
                    f"{scene.scene_id} level {raster.level}  rooms {r['room_tp']}/{len(gt.rooms)} found"
                    f" ({len(pred.rooms)} predicted), transitions {r['transition_tp']}/{len(gt.transitions)}"
                    f" ({len(pred.transitions)} predicted)  [{' '.join(tags)}]"
                )
                plot_segmentation(raster, pred, out_dir / f"{scene.scene_id}_L{raster.level}.png", gt=gt, title=title)

    metrics = summarize(records, name=name, split=split, n_scenes=len(folders),
                        operating_threshold=operating_threshold, iou=iou, failures=failures)
    out_metrics = Path(out_metrics)
    with atomic_path(out_metrics) as tmp:
        tmp.write_text(json.dumps(metrics, indent=2))
    if out_dir is not None:
        with atomic_path(out_dir / "per_scene.csv") as tmp:
            pd.DataFrame([r.row for r in records]).to_csv(tmp, index=False)
    return metrics
