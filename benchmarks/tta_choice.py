"""How params.yaml's test-time augmentation was chosen: settings compared on the validation houses.

    python benchmarks/tta_choice.py [--checkpoint models/segmenter-compact-multi.pt] [--out FILE]

Evaluates the multi-channel Mask R-CNN on the ``val`` split of ``data/scenes`` (``dvc repro synth``
makes it) without test-time augmentation, with four transforms and rooms voted, and with all
eight transforms and both classes voted. AP ranks every detection down to score 0.05, P/R/F1
count those at ``segmenter.score_threshold`` -- as the ``evaluate_*`` stages do. The test houses
are not looked at. Prints a table and writes the figures as JSON (default
``out/tta_choice.json``).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SETTINGS = {
    "none": None,
    "4 transforms, rooms voted": {"transforms": ["identity", "flip", "rot180", "flip_rot180"], "classes": ["room"]},
    "8 transforms, rooms and doorways voted": {
        "transforms": ["identity", "rot90", "rot180", "rot270", "flip", "flip_rot90", "flip_rot180", "flip_rot270"],
        "classes": ["room", "transition"],
    },
}
KEYS = ("room_ap50", "transition_ap50", "room_f1", "transition_f1", "seconds_per_level")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, default=ROOT / "models" / "segmenter-compact-multi.pt")
    p.add_argument("--scenes", type=Path, default=ROOT / "data" / "scenes")
    p.add_argument("--out", type=Path, default=ROOT / "out" / "tta_choice.json")
    args = p.parse_args()

    from dataclasses import asdict, replace

    from questmaps.config import load_config
    from questmaps.io.atomic import atomic_path
    from questmaps.segment.evaluate import AP_FLOOR, evaluate_segmenter
    from questmaps.segment.maskrcnn.predict import load_segmenter
    from questmaps.segment.tta import TTASegmenter

    config = load_config()
    operating = config.segmenter.score_threshold
    raster = asdict(config.raster)
    base = load_segmenter(args.checkpoint, score_threshold=AP_FLOOR)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, setting in SETTINGS.items():
            tta = None if setting is None else replace(config.segmenter.tta, **{
                k: tuple(v) if isinstance(v, list) else v for k, v in setting.items() if k != "enabled"})
            seg = base if tta is None else TTASegmenter.from_config(base, tta)
            m = evaluate_segmenter(scenes_dir=args.scenes, out_metrics=Path(tmp) / "m.json", segmenter=seg,
                                   split="val", raster_params=raster, name=name, operating_threshold=operating)
            results[name] = {k: m[k] for k in KEYS}
    print(f"{'setting':42s} " + " ".join(f"{k:>16s}" for k in KEYS))
    for name, r in results.items():
        print(f"{name:42s} " + " ".join(f"{r[k]:16.3f}" for k in KEYS))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out) as tmp_path:
        tmp_path.write_text(json.dumps({"split": "val", "checkpoint": str(args.checkpoint), "results": results},
                                       indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
