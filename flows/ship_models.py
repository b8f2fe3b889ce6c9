"""DVC stage ``ship_models``: the checkpoints ``questmaps map`` uses by default, with model cards.

    python -m flows.ship_models

Copies the contrastive labeler trained by ``train_labeler@contrastive`` to
``models/labeler-compact-contrastive.pt`` and writes a Markdown model card beside each shipped
checkpoint (segmenters multi and single, labeler) with the test metrics this pipeline measured.
The shipped files are DVC outputs kept in git (``cache: false``), so a fresh clone maps without
training.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from flows.common import ROOT, configure_environment, run_stage, stage_args

configure_environment()

from prefect import flow, task

from questmaps.io.atomic import atomic_path
from questmaps.label.model_card import write_labeler_card
from questmaps.segment.maskrcnn.card import write_model_card

SEGMENTER_NOTES = [
    ("Trained and evaluated on generated buildings only (questmaps.synth: houses, and office floors where "
     "the training data above lists them); real scans differ (clutter, scanner patterns, building styles "
     "the generator lacks)."),
    "The test split holds generator styles kept out of training (params.yaml synth.heldout_styles).",
]


@task
def ship_labeler(trained: Path, shipped: Path, metrics: Path) -> str:
    with atomic_path(shipped) as tmp:
        shutil.copyfile(trained, tmp)
    doc = json.loads(metrics.read_text()) if metrics.is_file() else None
    write_labeler_card(shipped, shipped.with_suffix(".md"), metrics=doc,
                       reproduce="dvc repro train_labeler evaluate_labeler ship_models")
    return str(shipped)


def _turned(doc: dict) -> str:
    """How the evaluated levels went in: turned onto their walls' axes or as scanned."""
    return "levels turned onto their walls' axes" if "+align" in str(doc.get("method", "")) else "levels as scanned"


@task
def segmenter_card(checkpoint: Path, metrics: Path, mode: str, tta_metrics: Path | None = None,
                   unaligned_metrics: Path | None = None) -> str:
    evaluations = {}
    if metrics.is_file():
        doc = json.loads(metrics.read_text())
        evaluations[f"test ({doc.get('n_scenes', '?')} scenes, {_turned(doc)})"] = doc
        for key, sub in sorted(doc.get("heldout", {}).items()):
            if isinstance(sub, dict):
                evaluations[f"test, {key.replace('_', ' ')}"] = sub
        if isinstance(doc.get("visible_transitions"), dict):
            evaluations["test, visible doorways only"] = doc["visible_transitions"]
    for path in (tta_metrics, unaligned_metrics):
        if path is not None and path.is_file():
            doc = json.loads(path.read_text())
            evaluations[f"test, with test-time augmentation, {_turned(doc)}"] = doc
    card = write_model_card(checkpoint, checkpoint.with_suffix(".md"), evaluations=evaluations,
                            notes=SEGMENTER_NOTES, reproduce=f"dvc repro train_segmenter@{mode} evaluate_segmenter@{mode}")
    return str(card)


@flow(name="ship_models")
def ship_models_flow(models: Path, metrics: Path) -> list[str]:
    done = [ship_labeler(models / "trained" / "labeler-contrastive.pt", models / "labeler-compact-contrastive.pt",
                         metrics / "labeler.json")]
    for mode in ("multi", "single"):
        ck = models / f"segmenter-compact-{mode}.pt"
        if ck.is_file():
            tta = metrics / "segmenter-tta.json" if mode == "multi" else None
            unaligned = metrics / "segmenter-tta-unaligned.json" if mode == "multi" else None
            done.append(segmenter_card(ck, metrics / f"segmenter-{mode}.json", mode, tta, unaligned))
    return done


def main() -> None:
    p = stage_args(__doc__.splitlines()[0])
    p.add_argument("--models", type=Path, default=ROOT / "models")
    p.add_argument("--metrics", type=Path, default=ROOT / "metrics")
    args = p.parse_args()
    for path in ship_models_flow(args.models, args.metrics):
        print("wrote", path)


if __name__ == "__main__":
    run_stage(main)
