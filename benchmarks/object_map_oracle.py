"""The upper bound that association leaves: each generated house's detections grouped by the
instance their mask came from (perfect association), lifted and fused with the same steps as
``questmaps.objects.fusion.fuse`` (lift, voxel downsample, largest DBSCAN cluster, at least
``min_detections``), then scored as ``benchmarks/object_map_house.py`` scores the fused map.

What this cannot reach, no association threshold can: it separates the association's share of
the misses from that of the frames (walk coverage, partial views, depth noise, pose drift).
``--clean`` renders without depth noise, missing depth or pose drift::

    .venv/bin/python benchmarks/object_map_oracle.py --seeds 0 1 --masks provided [--clean]
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict

import numpy as np

from questmaps.config import DetectConfig, ObjectMapConfig
from questmaps.embed import build_text_embedder
from questmaps.objects.boxes import fit_gravity_box
from questmaps.objects.detect import detect_frame
from questmaps.objects.detect_config import build_detectors
from questmaps.objects.evaluate import gt_boxes, match_boxes
from questmaps.objects.features import categories_of_objects
from questmaps.objects.lift import largest_cluster, lift_mask, voxel_downsample
from questmaps.synth.build import build_house
from questmaps.synth.render import render_house_frames

CLEAN = dict(depth_noise_sigma=0.0, missing_depth_share=0.0, pose_drift_m=0.0, pose_drift_deg=0.0)


def oracle_house(seed: int, *, masks: str, embedder, clean: bool) -> dict:
    house = build_house(seed=seed, min_rooms=3, max_rooms=8)
    cfg, om = DetectConfig(masks=masks), ObjectMapConfig()
    mask_gen, feats = build_detectors(cfg, categories=categories_of_objects(house.objects), embedder=embedder)
    clouds: dict[int, list[np.ndarray]] = defaultdict(list)
    for frame in render_house_frames(house, **(CLEAN if clean else {})):
        for det in detect_frame(frame, mask_gen, feats, **cfg.filter_kwargs()):
            pts = lift_mask(frame.depth_m, det.mask, frame.K, frame.pose, voxel_m=om.voxel_m,
                            dbscan_eps=om.dbscan_eps, dbscan_min_points=om.dbscan_min_points,
                            max_depth_m=om.max_depth_m)
            if len(pts) >= om.min_points:
                clouds[det.source_id].append(pts)
    boxes = []
    for parts in clouds.values():
        if len(parts) >= om.min_detections:
            pts = largest_cluster(voxel_downsample(np.concatenate(parts), om.voxel_m),
                                  eps=om.dbscan_eps, min_points=om.dbscan_min_points)
            boxes.append(fit_gravity_box(pts))
    pairs, ious = match_boxes(boxes, gt_boxes(house.objects))
    n_gt = len(house.objects)
    return {"seed": seed, "gt_objects": n_gt, "detected_objects": len(clouds), "objects": len(boxes),
            "precision": round(len(pairs) / max(len(boxes), 1), 4), "recall": round(len(pairs) / n_gt, 4),
            "mean_iou": round(float(ious.mean()) if len(ious) else float("nan"), 4)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--masks", choices=["render", "provided"], default="provided")
    ap.add_argument("--clean", action="store_true", help="no depth noise, missing depth or pose drift")
    args = ap.parse_args()
    embedder = build_text_embedder("minilm")
    for seed in args.seeds:
        print(json.dumps({**oracle_house(seed, masks=args.masks, embedder=embedder, clean=args.clean),
                          "masks": args.masks, "clean": args.clean}), flush=True)


if __name__ == "__main__":
    main()
