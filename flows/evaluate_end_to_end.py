"""DVC stage ``evaluate_end_to_end``: the complete pipeline scored as the paper's Table III.

    python -m flows.evaluate_end_to_end --scenes data/scenes --rasters data/rasters \
        --objects data/objects --models models/trained --out metrics/end_to_end.json \
        --plots plots/end_to_end [--segmenters maskrcnn multi single hybrid geometric gt]

Labelled room mAP@0.5 (``questmaps.pipeline.evaluate``) on the test split for every segmenter
(``gt``: ground-truth rooms), every trained labeler variant of params.yaml ``labeler.variants``
and both object sources: the scenes' ground-truth objects through the synthetic tagger, and the
3D object maps fused from posed RGB-D frames by the object_map stage (``--objects``; left out when
not given). Writes the metrics JSON, ``<plots>/table.md`` and one MLflow run per row, tagged with
the ablation.
"""

from __future__ import annotations

from pathlib import Path

from flows.common import configure_environment, run_stage, stage_args, write_json

configure_environment()

from prefect import flow, task

from questmaps.config import Config, load_config
from questmaps.io.atomic import atomic_path
from questmaps.tracking import log_run

SEGMENTERS = ("maskrcnn", "multi", "single", "hybrid", "geometric", "gt")


@task
def evaluate(scenes: Path, rasters: Path | None, objects: Path | None, models: Path, segmenters: list[str],
             config: Config) -> dict:
    from flows.evaluate_labeler import checkpoints_for
    from questmaps.embed import build_text_embedder
    from questmaps.label.registry import load_classifier
    from questmaps.pipeline.evaluate import ObjectSource, evaluate_end_to_end

    embedder = build_text_embedder("minilm")
    variants = list(config.labeler.variants)
    labelers = {v: load_classifier(p, embedder=embedder) for v, p in zip(variants, checkpoints_for(models, variants))}
    sources = {"gt": ObjectSource("gt")}
    if objects is not None:
        sources["fused"] = ObjectSource("fused", objects)
    return evaluate_end_to_end(scenes, config=config, segmenters=segmenters, labelers=labelers, embedder=embedder,
                               sources=sources, split="test", rasters_dir=rasters)


@flow(name="evaluate_end_to_end", validate_parameters=False)
def evaluate_end_to_end_flow(scenes: Path, rasters: Path | None, objects: Path | None, models: Path, out: Path,
                             plots: Path, config: Config, segmenters: list[str] | None = None) -> dict:
    from questmaps.metrics.end_to_end import results_table

    doc = evaluate(scenes, rasters, objects, models, list(segmenters or SEGMENTERS), config)
    write_json(out, doc)
    plots.mkdir(parents=True, exist_ok=True)
    with atomic_path(plots / "table.md") as tmp:
        tmp.write_text(f"Labelled room mAP@0.5 (%), {doc['n_scenes']} test scenes, {doc['n_levels']} levels\n\n"
                       + results_table(doc))
    for r in doc["results"]:
        log_run(
            experiment="end-to-end",
            run_name=f"e2e-{r['segmenter']}-{r['labeler']}-{r['objects']}",
            params={"segmenter": r["segmenter"], "labeler": r["labeler"], "objects": r["objects"]},
            metrics={"map50": r["map50"], **{f"ap50.{k}": v for k, v in r["per_class"].items()}},
            tags={"ablation": "end-to-end", "segmenter": r["segmenter"], "labeler": r["labeler"],
                  "objects": r["objects"], "protocol": doc["protocol"]},
        )
    return doc


def main() -> None:
    p = stage_args(__doc__.splitlines()[0])
    p.add_argument("--scenes", type=Path, required=True)
    p.add_argument("--rasters", type=Path, default=None, help="the rasterize stage's output (default: rasterise here)")
    p.add_argument("--objects", type=Path, default=None, help="the object_map stage's output (fused objects)")
    p.add_argument("--models", type=Path, required=True, help="folder of labeler-<variant>.pt")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--plots", type=Path, required=True)
    p.add_argument("--segmenters", nargs="+", default=list(SEGMENTERS), choices=list(SEGMENTERS))
    args = p.parse_args()
    doc = evaluate_end_to_end_flow(args.scenes, args.rasters, args.objects, args.models, args.out, args.plots,
                                   load_config(args.params), args.segmenters)
    from questmaps.metrics.end_to_end import results_table

    print(results_table(doc))


if __name__ == "__main__":
    run_stage(main)
