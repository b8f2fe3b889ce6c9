"""A Markdown model card for a segmenter checkpoint, written from the checkpoint's own meta.

Everything on the card comes from the checkpoint (training data, seeds, parameters, validation
metrics, date, command) plus the evaluation dicts the caller measured (e.g. test-split AP).
"""

from __future__ import annotations

import json
from pathlib import Path

from questmaps.cards import metric_table
from questmaps.io.atomic import atomic_path
from questmaps.segment.maskrcnn.checkpoint import read_checkpoint

_KEYS = ("room_ap50", "transition_ap50", "room_ap50_operating", "transition_ap50_operating", "room_f1",
         "transition_f1", "room_precision", "room_recall", "transition_precision", "transition_recall", "n_images")


def write_model_card(checkpoint: Path, out: Path, *, evaluations: dict[str, dict] | None = None,
                     notes: list[str] | None = None, reproduce: str | None = None) -> Path:
    """Write ``out`` (Markdown) for ``checkpoint``.

    evaluations: {"test (multi)": metrics dict, ...} from ``questmaps.metrics.segmentation``;
    reproduce: the command line that rebuilds the checkpoint (default: the one stored in it).
    """
    _, meta = read_checkpoint(Path(checkpoint))
    size_mb = Path(checkpoint).stat().st_size / 2**20
    arch = meta["arch"]
    p = meta.get("params", {})
    base = meta.get("finetuned_from")
    origin = ("Trained from scratch (no pretrained weights)." if not base else
              f"Trained from scratch (no pretrained weights) as {base.get('file', 'an earlier checkpoint')}, "
              f"then fine-tuned on the data below ({base.get('why', 'see the notes')}).")
    lines = [
        f"# {Path(checkpoint).name}",
        "",
        (f"Mask R-CNN (torchvision) room / transition segmenter, profile `{meta['profile']}`, "
         f"`{meta['mode']}`-channel input ({meta['in_channels']} channel(s)), {meta['image_size']} px "
         f"inputs, classes {meta.get('classes')}. File size {size_mb:.1f} MiB. {origin}"),
        "",
        "## Use",
        "",
        "```python",
        "from questmaps.segment.maskrcnn.predict import load_segmenter",
        f"seg = load_segmenter('models/{Path(checkpoint).name}')",
        "segmentation = seg.segment(raster)  # questmaps.raster.grid.Raster of one level",
        "# with test-time augmentation (mirrored / turned rasters, rooms voted):",
        "from questmaps.segment.tta import TTASegmenter",
        "segmentation = TTASegmenter(seg).segment(raster)",
        "# each level turned onto its walls' axes first (what `questmaps map` does by default):",
        "from questmaps.segment.align import AlignedSegmenter",
        "segmentation = AlignedSegmenter(TTASegmenter(seg)).segment(raster)",
        "```",
        "",
        "## Training data and seeds",
        "",
        "```json",
        json.dumps(meta.get("trained_on", {}), indent=2, sort_keys=True),
        "```",
        "",
        *([] if not base else ["Fine-tuned from:", "", "```json", json.dumps(base, indent=2, sort_keys=True),
                               "```", ""]),
        (f"Training seed {p.get('seed')}; epochs run {meta.get('epochs_run')} of {p.get('epochs')}; "
         f"date (UTC) {meta.get('date')}."),
        "",
        "## Parameters",
        "",
        "```json",
        json.dumps({k: v for k, v in p.items() if k != "arch"}, indent=2, sort_keys=True),
        "```",
        "",
        "Architecture:",
        "",
        "```json",
        json.dumps(arch, indent=2, sort_keys=True),
        "```",
        "",
        "## Metrics (measured)",
        "",
        ("AP@0.5 is COCO mask AP at IoU 0.5 (pycocotools) over every detection down to score 0.05, as COCO "
         "ranks them; `*_ap50_operating` is the AP of the instances kept at the operating threshold "
         "(params.yaml `segmenter.score_threshold`, what a map keeps), and P/R/F1 (RoomFormer-style greedy "
         "matches at IoU 0.5) count those. The validation row was measured during training on the kept "
         "instances only. 'Visible doorways' ignores the GT doorways the occupancy channels cannot show "
         "(closed doors, openings without a lintel, stairs)."),
        "",
        *metric_table({"val (best epoch, during training)": meta.get("metrics", {}).get("val", {}),
                       **(evaluations or {})}, _KEYS, "split / model"),
        "",
    ]
    if notes:
        lines += ["## Notes", "", *[f"- {n}" for n in notes], ""]
    lines += ["## Reproduce", "", "```bash", reproduce or meta.get("command", ""), "```", ""]
    with atomic_path(out) as tmp:
        tmp.write_text("\n".join(lines))
    return Path(out)
