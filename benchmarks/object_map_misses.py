"""Why the object map misses the GT objects it misses: each unmatched GT object of generated houses
(3D IoU < 0.25 with every fused box, as ``object_map_house.py`` scores them) put under one cause.

Runs the same house, frames, masks and settings as ``benchmarks/object_map_house.py`` (its
``measure_house``, so ``--cache`` shares its rendered frames) and reads what each stage left of a
missed object, in this order:

- ``unseen``: no frame shows it (``min_mask_px`` pixels of depth);
- ``few views``: fewer frames show it than the final filter asks of an object
  (``object_map.min_detections``, or ``min_detections_alone`` where that is lower and on), so no
  object of it can pass it;
- ``dropped``: no fused object holds a detection of it (its masks were filtered, lifted to too
  few points, or its detections made objects that the final filter dropped: views of different
  parts that never overlapped, captions too unlike to associate);
- ``merged``: the fused object holding most of its detections came mostly from another GT object
  (a neighbour absorbed it: a sink in its vanity, cushions on their sofa);
- ``split``: its detections lie in two or more fused objects of its own, none of them close
  enough;
- ``face``: its own fused object is under a third of its thickness (its thinnest side): the views
  saw one face of it (a wardrobe's doors, a shower's glass, a bathtub's top);
- ``short``: its own object holds under half its volume otherwise (a part seen);
- ``swollen``: its own object is more than twice its volume;
- ``offset``: its own object is about its size and in the wrong place (depth noise, pose error).

Prints one JSON line per house, then the counts by cause and by category, pooled::

    .venv/bin/python benchmarks/object_map_misses.py --seeds 5 6 7 2019 --masks render --cache /tmp/omb
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import object_map_house as omh  # noqa: E402  (the benchmark beside this file)

from questmaps.config import ObjectMapConfig  # noqa: E402
from questmaps.embed import build_text_embedder  # noqa: E402
from questmaps.io.frames import iter_frames  # noqa: E402
from questmaps.objects.boxes import box_iou_matrix  # noqa: E402
from questmaps.objects.evaluate import gt_boxes, match_boxes  # noqa: E402

CAUSES = ("unseen", "few views", "dropped", "merged", "split", "face", "short", "swollen", "offset")


def view_counts(folder: Path, *, min_px: int) -> Counter:
    """{instance id: frames showing it with at least ``min_px`` pixels of depth}."""
    counts: Counter = Counter()
    for f in iter_frames(folder):
        ids, n = np.unique(f.instances[np.isfinite(f.depth_m)], return_counts=True)
        counts.update(int(i) for i, c in zip(ids, n) if i and c >= min_px)
    return counts


def miss_cause(inst: int, gt_box, views: int, *, objects: list, boxes: list, min_detections: int) -> str:
    """The cause (one of ``CAUSES``) of GT instance ``inst`` (box ``gt_box``) going unmatched;
    ``objects``: the fused objects (their ``sources`` histograms), ``boxes`` their scored boxes."""
    if views == 0:
        return "unseen"
    if views < min_detections:
        return "few views"
    holders = [i for i, o in enumerate(objects) if o.sources.get(inst, 0) > 0]
    if not holders:
        return "dropped"
    best = max(holders, key=lambda i: objects[i].sources[inst])
    if max(objects[best].sources, key=objects[best].sources.get) != inst:
        return "merged"
    own = [i for i in holders if max(objects[i].sources, key=objects[i].sources.get) == inst]
    if len(own) > 1:
        return "split"
    box = boxes[best]
    if box.extent.min() < gt_box.extent.min() / 3:
        return "face"
    ratio = box.volume / max(gt_box.volume, 1e-9)
    if ratio < 0.5:
        return "short"
    if ratio > 2:
        return "swollen"
    return "offset"


def house_misses(seed: int, *, masks: str, embedder, object_map: dict, work: Path, cache: Path | None,
                 max_rooms: int, frames_settings: dict | None = None, **drawn) -> tuple[dict, list[dict]]:
    """(``measure_house``'s row, the house's missed GT objects); ``drawn``: ``measure_house``'s
    ``min_rooms``, ``style`` and ``two_storey_share``."""
    keep: dict = {}
    row = omh.measure_house(seed, masks=masks, embedder=embedder, object_map=object_map, work=work,
                            cache=cache, max_rooms=max_rooms, keep=keep, frames_settings=frames_settings, **drawn)
    house, result, records = keep["house"], keep["result"], keep["records"]
    objects = result.object_map.objects
    if len(objects) != len(records.boxes):
        raise RuntimeError(f"house {seed}: {len(objects)} fused objects but {len(records.boxes)} records")
    gts = gt_boxes(house.objects)
    pairs, _ = match_boxes(records.boxes, gts)
    matched = set(pairs[:, 1].tolist())
    iou = box_iou_matrix(list(records.boxes), gts)
    views = view_counts(keep["frames"], min_px=keep["min_px"])
    cfg = ObjectMapConfig(**object_map)
    min_det = cfg.min_detections  # the fewest views an object can be kept with
    if 0 < cfg.min_detections_alone < min_det:
        min_det = cfg.min_detections_alone
    misses = []
    for j, o in enumerate(house.objects):
        if j in matched:
            continue
        inst = o.object_id + 1  # the renderer's instance ids
        misses.append({
            "seed": seed, "category": o.category, "cause": miss_cause(
                inst, gts[j], views.get(inst, 0), objects=objects, boxes=records.boxes, min_detections=min_det),
            "views": views.get(inst, 0), "best_iou": round(float(iou[:, j].max()) if len(iou) else 0.0, 3),
            "size": [round(float(v), 2) for v in gts[j].extent],
        })
    return row, misses


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[5, 6, 7, 2019])
    ap.add_argument("--masks", choices=["render", "provided"], default="render")
    ap.add_argument("--min-rooms", type=int, default=3)
    ap.add_argument("--max-rooms", type=int, default=8)
    ap.add_argument("--style", nargs="*", default=[], metavar="KEY=VALUE", help="as object_map_house.py's --style")
    ap.add_argument("--two-storey-share", type=float, default=None, help="as object_map_house.py's")
    ap.add_argument("--object-map", nargs="*", default=[], metavar="KEY=VALUE",
                    help="object_map settings (params.yaml object_map keys) other than their defaults")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="frames settings (params.yaml frames keys) other than their defaults")
    ap.add_argument("--cache", type=Path, default=None, help="as object_map_house.py's --cache")
    ap.add_argument("--list", action="store_true", help="print every missed object too")
    args = ap.parse_args()
    import yaml

    om = {k: yaml.safe_load(v) for k, v in (a.split("=", 1) for a in args.object_map)}
    embedder = build_text_embedder("minilm")
    everything, gt_total = [], 0
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            row, misses = house_misses(seed, masks=args.masks, embedder=embedder, object_map=om, work=Path(tmp),
                                       cache=args.cache, max_rooms=args.max_rooms, min_rooms=args.min_rooms,
                                       style={k: yaml.safe_load(v) for k, v in (a.split("=", 1) for a in args.style)} or None,
                                       two_storey_share=args.two_storey_share,
                                       frames_settings={k: yaml.safe_load(v) for k, v in (a.split("=", 1) for a in args.set)})
            gt_total += row["gt_objects"]
            everything += misses
            print(json.dumps({"seed": seed, "gt_objects": row["gt_objects"], "missed": len(misses),
                              "odometry": row["odometry"], "causes": dict(Counter(m["cause"] for m in misses))}))
            if args.list:
                for m in misses:
                    print("  " + json.dumps(m))
    causes = Counter(m["cause"] for m in everything)
    by_cat = Counter(m["category"] for m in everything)
    print(json.dumps({"houses": len(args.seeds), "gt_objects": gt_total, "missed": len(everything),
                      "causes": {c: causes[c] for c in CAUSES if causes[c]},
                      "categories": dict(by_cat.most_common()), "masks": args.masks, "set": args.set, "object_map": args.object_map}))


if __name__ == "__main__":
    main()
