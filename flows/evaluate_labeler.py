"""DVC stage ``evaluate_labeler``: every trained variant on the same test rooms (Table II).

    python -m flows.evaluate_labeler --scenes data/scenes --models models/trained \
        --out metrics/labeler.json --plots plots/labeler

Reads params.yaml ``labeler`` (variants, seed, tagger, furnished_test_rooms). Writes the metrics
JSON (variants at the top level: ``contrastive.f1``), per-class tables and confusion matrices
under ``--plots``, and one MLflow run per variant. The zero-shot LLM baseline is reported as not
run unless ``--llm-path`` names a local causal language model.
"""

from __future__ import annotations

from pathlib import Path

from flows.common import configure_environment, run_stage, stage_args

configure_environment()

from prefect import flow, task

from questmaps.config import LabelerConfig, load_config, to_plain
from questmaps.errors import InputError
from questmaps.label.evaluate import evaluate_labeler


def checkpoints_for(models: Path, variants: list[str]) -> list[Path]:
    """``models/labeler-<variant>.pt`` for each variant, in the params order, or the one shipped
    checkpoint named ``labeler-<profile>-<variant>.pt`` (as in ``models/``); all must exist."""
    def find(v: str) -> Path:
        exact = models / f"labeler-{v}.pt"
        shipped = sorted(models.glob(f"labeler-*-{v}.pt"))
        return shipped[0] if not exact.is_file() and len(shipped) == 1 else exact

    paths = [find(v) for v in variants]
    missing = [p.name for p in paths if not p.is_file()]
    if missing:
        raise InputError(f"labeler checkpoints missing: {', '.join(missing)} (run dvc repro train_labeler)", models)
    return paths


@task
def evaluate(scenes: Path, models: Path, out: Path, plots: Path, labeler: LabelerConfig,
             llm_path: Path | None, objects: Path | None = None) -> dict:
    return evaluate_labeler(
        checkpoints=checkpoints_for(models, list(labeler.variants)),
        scenes_dir=scenes, out_metrics=out, out_dir=plots, split="test", seed=labeler.seed,
        furnished_test_rooms=labeler.furnished_test_rooms, llm_path=llm_path,
        tagger=to_plain(labeler.tagger), objects_dir=objects,
    )


@flow(name="evaluate_labeler", validate_parameters=False)
def evaluate_labeler_flow(scenes: Path, models: Path, out: Path, plots: Path, labeler: LabelerConfig,
                          llm_path: Path | None = None, objects: Path | None = None) -> dict:
    return evaluate(scenes, models, out, plots, labeler, llm_path, objects)


def main() -> None:
    p = stage_args(__doc__.splitlines()[0])
    p.add_argument("--scenes", type=Path, required=True)
    p.add_argument("--models", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--plots", type=Path, required=True)
    p.add_argument("--llm-path", type=Path, default=None, help="local causal LM folder (zero-shot baseline)")
    p.add_argument("--objects", type=Path, default=None,
                   help="the object_map stage's output: also score every variant with the fused objects")
    args = p.parse_args()
    res = evaluate_labeler_flow(args.scenes, args.models, args.out, args.plots,
                                load_config(args.params).labeler, args.llm_path, args.objects)
    for v in res["variants"]:
        s = res[v]
        print(v, s.get("status") or {k: round(s[k], 4) for k in ("precision", "recall", "f1", "map")})


if __name__ == "__main__":
    run_stage(main)
