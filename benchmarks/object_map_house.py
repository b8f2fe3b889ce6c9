"""The object map of generated houses against their ground truth (issue targets: recall >= 0.90,
precision >= 0.85 at 3D IoU 0.25, association accuracy >= 0.95 on GT rooms).

Each house is rendered (``questmaps.synth.render``, the ``frames`` defaults), masked by the
``render`` mask generator (its realistic faults) or the clean instance masks (``--masks provided``),
captioned by the tagger and embedded with the bundled sentence encoder, fused, assigned to the GT
rooms, and scored: ``recall`` over all GT objects (the headline), ``recall_visible`` over those
the frames show at all (``questmaps.objects.evaluate.visible_object_ids``). Prints one JSON line
per house and the mean::

    .venv/bin/python benchmarks/object_map_house.py --seeds 0 1 2 --masks render

``--object-map KEY=VALUE ...`` sets ``object_map`` keys (as in params.yaml) for a before/after run,
e.g. ``--object-map box_flat_ratio=0 merge_box_iou=0``.

``--style KEY=VALUE ...``, ``--min-rooms`` and ``--two-storey-share`` draw other buildings
(``questmaps.synth.build.build_house``'s arguments), e.g. the 34-room office floor of
``benchmarks/floors.py``: ``--seeds 3 --min-rooms 34 --max-rooms 34 --two-storey-share 0 --style
building=office footprint=L wall_style=manhattan n_rooms=34``. Each row has the process's peak
resident memory so far (``peak_rss_mb``; the last row's is the run's).

``--cache DIR`` keeps each house's rendered frames, its scan and the ids its frames show under
``DIR/<code>/<settings>/`` (``code``: a hash of the import closure of the renderer and the
scanner; ``settings``: the seed, room counts and frames settings), so a before/after comparison
renders each house once. A killed run leaves no half-written house (``flows.common.completed_work``).
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from questmaps.config import ObjectMapConfig
from questmaps.embed import build_text_embedder
from questmaps.io.frames import write_frames
from questmaps.objects.detect_config import DetectConfig, build_detectors
from questmaps.objects.evaluate import (
    association_accuracy,
    evaluate_object_map,
    gt_boxes,
    visible_object_ids,
)
from questmaps.objects.export import build_object_map
from questmaps.objects.features import categories_of_objects
from questmaps.objects.rooms import assign_records, gt_room_segmentations
from questmaps.synth.build import build_house
from questmaps.synth.render import render_house_frames

_RUN_ID = f"{time.time_ns()}"


@functools.cache
def _cache_code() -> str:
    """A hash of the code that renders and scans a house (its import closure)."""
    root = Path(__file__).resolve().parents[1]
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    from flows.closure import import_closure
    from flows.common import content_hash

    files = set()
    for module in ("questmaps.synth.build", "questmaps.synth.render", "questmaps.synth.scan",
                   "questmaps.io.frames"):
        files |= set(import_closure(module))
    return content_hash(sorted(f for f in files if "__pycache__" not in f.parts))


def _render_house(house, seed: int, kw: dict, *, min_px: int, with_scan: bool, dst: Path) -> dict:
    """Render ``house``'s frames into ``dst/frames`` (and its scan into ``dst/scan.npy``); the row
    {visible: the GT object ids the frames show, render_seconds}."""
    visible: set[int] = set()

    def frames():  # the GT objects the frames show at all, counted as they are rendered
        for f in render_house_frames(house, **kw):
            visible.update(visible_object_ids([(f.instances, f.depth_m)], min_px=min_px))
            yield f

    t0 = time.perf_counter()
    write_frames(dst / "frames", frames())
    render_s = time.perf_counter() - t0
    if with_scan:
        # The building's scan in the same world frame, as a scene folder holds it (the frames
        # are registered against it when object_map.register_to_scan is on).
        from questmaps.synth.scan import scan_house

        scan, _ = scan_house(house, rng=np.random.default_rng(seed), threads=1)
        np.save(dst / "scan.npy", scan)
    return {"visible": sorted(int(i) for i in visible), "render_seconds": round(render_s, 2), "made_by": _RUN_ID}


def measure_house(seed: int, *, masks: str, embedder, frames_per_room: int | None = None,
                  frames_settings: dict | None = None, refine_poses: bool | None = None,
                  register_to_scan: bool | None = None, object_map: dict | None = None,
                  min_rooms: int = 3, max_rooms: int = 8, style: dict | None = None,
                  two_storey_share: float | None = None, work: Path, cache: Path | None = None,
                  keep: dict | None = None) -> dict:
    """One house's row (see the module doc). ``keep``, where given, is filled with what the row was
    scored from: ``house``, ``result`` (``build_object_map``'s), ``records`` (assigned to the GT
    rooms), ``frames`` (the rendered frames' folder) and ``min_px``."""
    drawn = ({} if style is None else {"style": dict(style)}) | (
        {} if two_storey_share is None else {"two_storey_share": float(two_storey_share)})
    house = build_house(seed=seed, min_rooms=min_rooms, max_rooms=max_rooms, **drawn)
    kw = dict(frames_settings or {}) | ({} if frames_per_room is None else {"frames_per_room": frames_per_room})
    om = ObjectMapConfig(**(dict(object_map or {})
                            | ({} if refine_poses is None else {"refine_poses": refine_poses})
                            | ({} if register_to_scan is None else {"register_to_scan": register_to_scan})))
    cfg = DetectConfig(masks=masks)
    with_scan = om.refine_poses and om.register_to_scan
    render = dict(house=house, seed=seed, kw=kw, min_px=cfg.min_mask_px, with_scan=with_scan)
    if cache is None:
        dst = work / f"house{seed}"
        row = _render_house(**render, dst=dst)
    else:
        settings = json.dumps({"seed": seed, "min_rooms": min_rooms, "max_rooms": max_rooms, "frames": kw,
                               "min_px": cfg.min_mask_px, "scan": with_scan} | drawn, sort_keys=True, default=str)
        dst = cache / _cache_code() / hashlib.sha256(settings.encode()).hexdigest()[:16]
        from flows.common import (
            completed_work,  # importable once _cache_code put the repository on the path
        )

        row = completed_work(dst, lambda tmp: _render_house(**render, dst=tmp))
    cached = cache is not None and row.get("made_by") != _RUN_ID  # rendered by an earlier run
    folder, visible, render_s = dst / "frames", set(row["visible"]), row["render_seconds"]
    mask_gen, feats = build_detectors(cfg, categories=categories_of_objects(house.objects), embedder=embedder)
    scan = np.load(dst / "scan.npy") if with_scan else None
    t0 = time.perf_counter()
    result = build_object_map(folder, mask_generator=mask_gen, feature_extractor=feats, progress=False,
                              config=om, reference_points=scan, levels=house.levels,
                              detect_kwargs=cfg.filter_kwargs())
    seconds = time.perf_counter() - t0
    segs = gt_room_segmentations(house.rooms)
    records, _ = assign_records(result.records, segmentations=segs, levels=house.levels)
    scores = evaluate_object_map(records.boxes, records.captions, house.objects,
                                 pred_room_ids=list(records.room_ids), visible_ids=visible)
    # the association step alone: GT object centres on the GT rooms
    gt_cent = np.array([b.center for b in gt_boxes(house.objects)])
    gt_assign, _ = assign_records(
        records.__class__(captions=[o.category for o in house.objects], embeddings=np.zeros((len(gt_cent), 1)),
                          boxes=gt_boxes(house.objects), centroids=gt_cent, detections=np.ones(len(gt_cent)),
                          source_ids=np.zeros(len(gt_cent)), room_ids=np.zeros(len(gt_cent)),
                          levels=np.zeros(len(gt_cent))),
        segmentations=segs, levels=house.levels)
    if keep is not None:
        keep.update(house=house, result=result, records=records, frames=folder, min_px=cfg.min_mask_px)
    n_frames = result.frames.read
    return {
        "seed": seed, "rooms": len(house.rooms), "gt_objects": len(house.objects), "frames": n_frames,
        "render_seconds": round(render_s, 2), "frames_cached": cached, "seconds": round(seconds, 2), "frames_per_s": round(n_frames / seconds, 2),
        **{k: round(v, 4) for k, v in scores.items()},
        "gt_association_accuracy": round(association_accuracy(
            list(gt_assign.room_ids), [o.room_id for o in house.objects]), 4),
        "detections": result.detect.kept, "stats": result.object_map.stats,
        "odometry": vars(result.odometry),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--masks", choices=["render", "provided"], default="render")
    ap.add_argument("--frames-per-room", type=int, default=None)
    ap.add_argument("--min-rooms", type=int, default=3)
    ap.add_argument("--max-rooms", type=int, default=8)
    ap.add_argument("--style", nargs="*", default=[], metavar="KEY=VALUE",
                    help="style keys of the buildings drawn (questmaps.synth.style), e.g. building=office")
    ap.add_argument("--two-storey-share", type=float, default=None,
                    help="share of two-storey buildings (default: build_house's)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="frames settings (params.yaml frames keys) other than their defaults")
    ap.add_argument("--refine-poses", choices=["on", "off"], default=None,
                    help="object_map.refine_poses (default: its default)")
    ap.add_argument("--register-to-scan", choices=["on", "off"], default=None,
                    help="object_map.register_to_scan (default: its default)")
    ap.add_argument("--object-map", nargs="*", default=[], metavar="KEY=VALUE",
                    help="object_map settings (params.yaml object_map keys) other than their defaults")
    ap.add_argument("--cache", type=Path, default=None,
                    help="keep each house's frames and scan here and reuse them (default: render every run)")
    args = ap.parse_args()
    embedder = build_text_embedder("minilm")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            row = measure_house(seed, masks=args.masks, embedder=embedder, frames_per_room=args.frames_per_room,
                                frames_settings={k: yaml.safe_load(v) for k, v in (a.split("=", 1) for a in args.set)},
                                refine_poses=None if args.refine_poses is None else args.refine_poses == "on",
                                register_to_scan=None if args.register_to_scan is None else args.register_to_scan == "on",
                                object_map={k: yaml.safe_load(v) for k, v in (a.split("=", 1) for a in args.object_map)},
                                min_rooms=args.min_rooms, max_rooms=args.max_rooms,
                                style={k: yaml.safe_load(v) for k, v in (a.split("=", 1) for a in args.style)} or None,
                                two_storey_share=args.two_storey_share, work=Path(tmp), cache=args.cache)
            print(json.dumps(row))
            rows.append(row)
    keys = ("precision", "recall", "recall_visible", "f1", "mean_iou", "caption_accuracy", "association_accuracy",
            "gt_association_accuracy", "frames", "render_seconds", "seconds", "frames_per_s")
    print(json.dumps({"mean": {k: round(float(np.nanmean([r[k] for r in rows])), 4) for k in keys},
                      "peak_rss_mb": max(r["peak_rss_mb"] for r in rows),
                      "masks": args.masks, "houses": len(rows), "set": args.set, "object_map": args.object_map,
                      "refine_poses": args.refine_poses, "register_to_scan": args.register_to_scan}))


if __name__ == "__main__":
    main()
