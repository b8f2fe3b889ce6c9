"""How params.yaml's level alignment was chosen: with and without it, on the validation houses.

    python benchmarks/align_choice.py [--checkpoint models/segmenter-compact-multi.pt] [--out FILE]

Evaluates the multi-channel Mask R-CNN on the ``val`` split of ``data/scenes`` (``dvc repro synth``
makes it) as scanned and turned onto the walls' axes (``questmaps.segment.align``), each without
and with the test-time augmentation of params.yaml ``segmenter.tta``, and turned with all eight
dihedral transforms voted. AP ranks every
detection down to score 0.05, P/R/F1 count those at ``segmenter.score_threshold``, as the
``evaluate_*`` stages do; the room AP of the turned levels (``rotated``: the generator's turn is
not a multiple of 90 degrees) is listed apart. The test houses are not looked at. Prints a table
and writes the figures as JSON (default ``out/align_choice.json``).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
KEYS = ("room_ap50", "transition_ap50", "room_f1", "transition_f1", "rotated_room_ap50", "seconds_per_level")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, default=ROOT / "models" / "segmenter-compact-multi.pt")
    p.add_argument("--scenes", type=Path, default=ROOT / "data" / "scenes")
    p.add_argument("--out", type=Path, default=ROOT / "out" / "align_choice.json")
    args = p.parse_args()

    from dataclasses import asdict

    from questmaps.config import load_config
    from questmaps.io.atomic import atomic_path
    from questmaps.segment.align import AlignedSegmenter
    from questmaps.segment.evaluate import AP_FLOOR, evaluate_segmenter
    from questmaps.segment.maskrcnn.predict import load_segmenter
    from questmaps.segment.tta import TTASegmenter

    config = load_config()
    section = config.segmenter
    operating = section.score_threshold
    align = section.align
    raster = asdict(config.raster)
    base = load_segmenter(args.checkpoint, score_threshold=AP_FLOOR)
    tta = TTASegmenter.from_config(base, section.tta)
    settings = {
        "as scanned": base,
        "turned": AlignedSegmenter.from_config(base, align),
        "as scanned, tta": tta,
        "turned, tta": AlignedSegmenter.from_config(tta, align),
        "turned, tta x8": AlignedSegmenter.from_config(TTASegmenter(base, classes=tta.classes), align),
    }
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, seg in settings.items():
            m = evaluate_segmenter(scenes_dir=args.scenes, out_metrics=Path(tmp) / "m.json", segmenter=seg,
                                   split="val", raster_params=raster, name=name, operating_threshold=operating)
            m["rotated_room_ap50"] = (m["per_style"].get("rotated") or {}).get("room_ap50")
            results[name] = {k: m[k] for k in KEYS}
    print(f"{'setting':18s} " + " ".join(f"{k:>18s}" for k in KEYS))
    for name, r in results.items():
        print(f"{name:18s} " + " ".join(f"{r[k]:18.3f}" if r[k] is not None else f"{'-':>18s}" for k in KEYS))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out) as tmp_path:
        tmp_path.write_text(json.dumps({"split": "val", "checkpoint": str(args.checkpoint), "align": align,
                                        "results": results}, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
