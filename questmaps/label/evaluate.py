"""The ``evaluate_labeler`` stage: every variant's checkpoint on the same test rooms (ground-truth
object-to-room association, as in the paper's Table II), metrics JSON + per-class tables +
confusion matrices, logged to MLflow.

Test rooms: the ``split`` rooms of the scene folders, captioned by the synthetic tagger with the
evaluation seed. Optionally (``furnished_test_rooms``) a larger held-out set of furnished rooms at
the natural Matterport3D label frequencies, reported separately as ``furnished_test``: the scene
test split of a small benchmark has few rooms of the rare types.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from questmaps.embed.text import TextEmbedder, build_text_embedder
from questmaps.errors import CheckpointError, InputError
from questmaps.io.atomic import atomic_path
from questmaps.label.checkpoint import read_checkpoint
from questmaps.label.data import RoomObjects, furnished_rooms, labeled, rooms_from_scene_folders
from questmaps.label.llm import NOT_RUN_REASON
from questmaps.label.registry import VARIANT_TITLES, load_classifier
from questmaps.metrics.labeling import labeling_metrics, write_labeling_report

FURNISHED_TEST_SEED_OFFSET = 104_729  # keeps furnished test rooms apart from training seeds
KEYS = ("precision", "recall", "f1", "map", "accuracy", "rare_precision", "rare_recall", "rare_f1", "rare_map")


def score_classifier(model, rooms: list[RoomObjects], *, out_dir: Path | None, prefix: str) -> dict:
    """Predict ``rooms`` (labeled ones only) with ``model``; returns the summary dict and writes
    the per-class table and confusion matrix under ``out_dir`` when given."""
    rooms = labeled(rooms)
    if not rooms:
        raise InputError("no test rooms with one of the 23 labels")
    res = model.predict_rooms(rooms)
    report = labeling_metrics([r.label for r in rooms], res.labels, res.probs)
    summary = dict(report.summary)
    summary["n_empty_rooms"] = int(sum(1 for r in rooms if not len(r)))
    if out_dir is not None:
        paths = write_labeling_report(report, out_dir, prefix=prefix)
        summary["artifacts"] = {k: p.name for k, p in paths.items()}
    return summary


def ordering_checks(variants: dict[str, dict], key: str = "f1") -> dict:
    """The paper's ordering (Contrastive >= Logits > Averaged > best of Embedding/GNN/Statistical,
    Ours >= best baseline + 0.10 F1), each as measured booleans (None where a variant is missing)."""
    f = {v: s.get(key) for v, s in variants.items() if isinstance(s, dict) and key in s}
    base = [f[v] for v in ("embedding", "gnn", "statistical") if v in f]
    best_base = max(base) if base else None

    def cmp(a, b, margin=0.0, strict=False):
        if a is None or b is None:
            return None
        return bool(a > b + margin) if strict else bool(a >= b + margin)

    return {
        "best_baseline_f1": best_base,
        "contrastive_ge_logits": cmp(f.get("contrastive"), f.get("logits")),
        "logits_gt_averaged": cmp(f.get("logits"), f.get("averaged"), strict=True),
        "averaged_gt_best_baseline": cmp(f.get("averaged"), best_base, strict=True),
        "ours_10pt_above_best_baseline": cmp(f.get("contrastive"), best_base, margin=0.10),
        "contrastive_f1_ge_0.75": None if f.get("contrastive") is None else bool(f["contrastive"] >= 0.75),
    }


def evaluate_labeler(
    *,
    checkpoints: list[str | Path],
    scenes_dir: str | Path | None,
    out_metrics: str | Path,
    out_dir: str | Path,
    split: str = "test",
    seed: int = 0,
    furnished_test_rooms: int = 0,
    llm_path: str | Path | None = None,
    clip_weights: Path | None = None,
    tagger: dict | None = None,
    text_embedder: TextEmbedder | None = None,
    track: bool = True,
    objects_dir: str | Path | None = None,
) -> dict:
    """Score every checkpoint (all of one embedder) on the test rooms; write ``out_metrics``
    (JSON) and per-variant ``<variant>_per_class.csv`` / ``_confusion.png`` / ``_confusion.csv``
    plus ``summary.csv`` under ``out_dir``. Returns the metrics dict.

    objects_dir: the test scenes' fused 3D object maps (the object_map stage's output): every
    variant is scored a second time on the same rooms holding the objects found in the frames
    (``fused_objects``), and ``fused_gap`` gives F1 with GT objects minus F1 with fused ones."""
    if not checkpoints:
        raise InputError("no labeler checkpoints to evaluate")
    metas = [(Path(p), read_checkpoint(p)[0]) for p in checkpoints]
    names = {m["embedder"] for _, m in metas}
    if len(names) != 1:
        raise CheckpointError(f"checkpoints come from different embedders: {sorted(names)}")
    emb = text_embedder or build_text_embedder(names.pop(), weights=clip_weights)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    test: list[RoomObjects] = []
    if scenes_dir is not None:
        test = rooms_from_scene_folders(scenes_dir, split=split, embedder=emb, seed=seed, tagger=tagger)
    extra = furnished_rooms(furnished_test_rooms, embedder=emb, seed=seed + FURNISHED_TEST_SEED_OFFSET,
                            label_power=1.0, tagger=tagger) if furnished_test_rooms else []
    if not labeled(test) and not extra:
        raise InputError(f"no labeled {split} rooms to evaluate on", scenes_dir)
    # variants sit at the top level ("contrastive.f1"), as DVC metrics and the retrain flow read them
    scores: dict[str, dict] = {}
    result: dict = {"split": split, "n_rooms": len(labeled(test)), "embedder": emb.name}
    if extra:
        result["furnished_test"] = {"n_rooms": len(extra)}
    furnished: dict[str, dict] = {}
    for path, meta in metas:
        model = load_classifier(path, embedder=emb)
        variant = meta["variant"]
        if labeled(test):
            scores[variant] = score_classifier(model, test, out_dir=out_dir, prefix=f"{variant}_") | {
                "checkpoint": path.name, "title": VARIANT_TITLES[variant]}
        if extra:
            furnished[variant] = score_classifier(
                model, extra, out_dir=out_dir, prefix=f"furnished_{variant}_")
    if llm_path is None:
        scores["llm"] = {"status": "not run", "reason": NOT_RUN_REASON, "title": VARIANT_TITLES["llm"]}
    else:
        from questmaps.label.llm import ZeroShotLLMLabeler

        llm = ZeroShotLLMLabeler(model_dir=llm_path)
        if labeled(test):
            scores["llm"] = score_classifier(llm, test, out_dir=out_dir, prefix="llm_") | {
                "model": llm.name, "title": VARIANT_TITLES["llm"]}
    if objects_dir is not None and scenes_dir is not None:
        from questmaps.label.data import rooms_from_object_maps

        fused_rooms = rooms_from_object_maps(scenes_dir, objects_dir, split=split, embedder=emb)
        fused = {"n_rooms": len(labeled(fused_rooms))}
        for path, meta in metas:
            fused[meta["variant"]] = score_classifier(load_classifier(path, embedder=emb), fused_rooms,
                                                      out_dir=out_dir, prefix=f"fused_{meta['variant']}_")
        result["fused_objects"] = fused
        result["fused_gap"] = {v: round(scores[v]["f1"] - fused[v]["f1"], 4)
                               for v in fused if v in scores and "f1" in scores[v]}
    result |= scores
    result["variants"] = sorted(scores)
    result["ordering"] = ordering_checks(scores)
    if extra:
        result["furnished_test"] |= furnished | {"variants": sorted(furnished), "ordering": ordering_checks(furnished)}
    _write_summary(result, out_dir / "summary.csv")
    with atomic_path(out_metrics) as tmp:
        tmp.write_text(json.dumps(result, indent=2, sort_keys=True, default=_json_default))
    if track:
        _log(result, out_dir, {meta["variant"]: path for path, meta in metas})
    return result


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    raise TypeError(type(x).__name__)


def _write_summary(result: dict, path: Path) -> None:
    import pandas as pd

    rows = []
    scenes = {v: result[v] for v in result["variants"]}
    ft = result.get("furnished_test", {})
    furnished = {v: ft[v] for v in ft.get("variants", [])}
    fo = result.get("fused_objects", {})
    fused = {v: fo[v] for v in result["variants"] if isinstance(fo.get(v), dict)}
    for section, variants in (("scenes", scenes), ("furnished", furnished), ("fused_objects", fused)):
        for v, s in variants.items():
            rows.append({"set": section, "variant": v, "title": VARIANT_TITLES[v], "status": s.get("status", "run")}
                        | {k: s.get(k) for k in KEYS})
    with atomic_path(path) as tmp:
        pd.DataFrame(rows).to_csv(tmp, index=False, float_format="%.4f")


def _log(result: dict, out_dir: Path, checkpoints: dict[str, Path]) -> None:
    """One MLflow run per variant, tagged with the checkpoint it scored (sha256, training run)."""
    from questmaps.tracking import ablation_tags, log_run, scored_checkpoint_tags

    for v in result["variants"]:
        s = result[v]
        arts = [out_dir / name for name in s.get("artifacts", {}).values()]
        extra = result.get("furnished_test", {}).get(v, {})
        fused = result.get("fused_objects", {}).get(v, {})
        metrics = ({k: s[k] for k in KEYS if k in s} | {f"furnished_{k}": extra[k] for k in KEYS if k in extra}
                   | {f"fused_{k}": fused[k] for k in KEYS if k in fused})
        if v in result.get("fused_gap", {}):
            metrics["fused_gap"] = result["fused_gap"][v]
        log_run(experiment="labeler", run_name=f"evaluate-{v}", params={"variant": v, "split": result["split"],
                "embedder": result["embedder"], "n_rooms": result["n_rooms"]}, metrics=metrics,
                artifacts=arts, tags={"stage": "evaluate_labeler", "status": s.get("status", "run")}
                | (scored_checkpoint_tags(checkpoints[v], experiment="labeler", variant=v) if v in checkpoints
                   else ablation_tags(variant=v)))
