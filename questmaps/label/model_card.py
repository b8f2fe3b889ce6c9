"""A Markdown model card for a labeler checkpoint, written from the checkpoint's own meta.

Everything on the card comes from the checkpoint (variant, embedder, training data, seeds,
settings, validation history, date) plus the test metrics the caller measured
(``questmaps.label.evaluate``'s JSON).
"""

from __future__ import annotations

import json
from pathlib import Path

from questmaps.cards import metric_table
from questmaps.io.atomic import atomic_path
from questmaps.label.checkpoint import read_checkpoint

_KEYS = ("precision", "recall", "f1", "map", "accuracy", "rare_f1", "rare_map")


def metric_rows(metrics: dict) -> dict[str, dict]:
    """Rows of the card's table from ``metrics/labeler.json``: scene test rooms and furnished test rooms."""
    rows = {}
    for v in metrics.get("variants", []):
        if isinstance(metrics.get(v), dict) and "f1" in metrics[v]:
            rows[f"scene test rooms ({metrics.get('n_rooms')}) / {v}"] = metrics[v]
    ft = metrics.get("furnished_test", {})
    for v in ft.get("variants", []):
        rows[f"furnished test rooms ({ft.get('n_rooms')}) / {v}"] = ft[v]
    return rows


def write_labeler_card(checkpoint: Path, out: Path, *, metrics: dict | None = None, reproduce: str = "",
                       notes: list[str] | None = None) -> Path:
    """Write ``out`` (Markdown) for the labeler ``checkpoint``; ``metrics``: the evaluation JSON."""
    meta, _ = read_checkpoint(checkpoint)
    size_mb = Path(checkpoint).stat().st_size / 2**20
    settings = {k: meta.get(k) for k in ("variant", "profile", "embedder", "dim", "phrase_wording", "tau",
                                        "max_objects", "pooling", "encoder", "epochs", "lr") if k in meta}
    hist = meta.get("history", {})
    lines = [
        f"# {Path(checkpoint).name}",
        "",
        (f"Room labeler, variant `{meta['variant']}`, profile `{meta.get('profile')}`: a CLS-token transformer "
         f"over the {meta['dim']}-d `{meta['embedder']}` embeddings of a room's object captions, its CLS output "
         "aligned with the room-phrase text embeddings. Trained from scratch on the synthetic benchmark. "
         f"File size {size_mb:.1f} MiB; created (UTC) {meta.get('created')}."),
        "",
        "## Use",
        "",
        "```python",
        "from questmaps.label.registry import load_labeler",
        f"labeler = load_labeler('models/{Path(checkpoint).name}')",
        "result = labeler.label_rooms([object_embeddings], areas_m2=[12.0])  # labels, scores, room embeddings",
        "```",
        "",
        "Rooms with no objects get a label from the room-area prior with a low score (`source: area prior`).",
        "",
        "## Training data and seeds",
        "",
        "```json",
        json.dumps({"training_data": meta.get("training_data"), "seeds": meta.get("seeds")}, indent=2,
                   sort_keys=True, default=str),
        "```",
        "",
        "## Settings",
        "",
        "```json",
        json.dumps(settings, indent=2, sort_keys=True, default=str),
        "```",
        "",
    ]
    if hist.get("val_accuracy"):
        lines += [(f"Validation accuracy: best {max(hist['val_accuracy']):.4f} over {len(hist['val_accuracy'])} "
                   f"epochs; training time {hist.get('seconds', 0.0):.0f} s."), ""]
    if meta.get("phrase_wording_scores"):
        lines += ["Room-phrase wording chosen on validation rooms (averaged-embedding accuracy): "
                  + ", ".join(f"{w} {a:.3f}" for w, a in meta["phrase_wording_scores"].items()), ""]
    if metrics:
        lines += ["## Metrics (measured on the synthetic test split)", "",
                  ("Weighted by support over the 23 Matterport3D room types; mAP is the mean over classes "
                   "present of average precision; rare = classes with at most 1 % of Matterport3D regions."), "",
                  *metric_table(metric_rows(metrics), _KEYS, "set / variant"), ""]
    if notes:
        lines += ["## Notes", "", *[f"- {n}" for n in notes], ""]
    lines += ["## Reproduce", "", "```bash", reproduce, "```", ""]
    with atomic_path(out) as tmp:
        tmp.write_text("\n".join(lines))
    return Path(out)
