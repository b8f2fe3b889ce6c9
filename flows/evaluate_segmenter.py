"""DVC stage ``evaluate_segmenter@<segmenter>``: AP@0.5 and P/R/F1 on the synthetic test split.

    python -m flows.evaluate_segmenter --scenes data/scenes --segmenter multi \
        --out metrics/segmenter-multi.json --plots plots/segmenter-multi

``--segmenter``: multi | single (the Mask R-CNN checkpoints ``models/segmenter-compact-<mode>.pt``),
geometric (training-free), hybrid (the multi-channel checkpoint with geometric fill-in; with
test-time augmentation when ``segmenter.tta.enabled``) or tta (the multi-channel checkpoint with
the test-time augmentation of ``segmenter.tta``, whether enabled or not). Every Mask R-CNN
segmenter sees each level turned onto its walls' axes when ``segmenter.align.enabled``
(``questmaps.segment.align``); ``--no-align`` leaves the levels as scanned (the alignment
ablation). Reads params.yaml ``segmenter`` and ``raster``. The metrics go to the JSON file and to
one MLflow run tagged with the ablation.
"""

from __future__ import annotations

from pathlib import Path

from flows.common import configure_environment, run_stage, stage_args

configure_environment()

from prefect import flow, task

from questmaps.config import Config, load_config, to_plain
from questmaps.segment.build import (
    EVALUATED,
    build_evaluated_segmenter,
    default_segmenter_checkpoint,
)
from questmaps.segment.evaluate import evaluate_segmenter
from questmaps.tracking import log_run, scored_checkpoint_tags


@task
def evaluate(scenes: Path, name: str, out: Path, plots: Path, config: Config, align: bool = True,
             rasters: Path | None = None) -> dict:
    seg, operating = build_evaluated_segmenter(config, name, align=align)
    return evaluate_segmenter(
        scenes_dir=scenes, out_metrics=out, segmenter=seg, out_dir=plots, split="test",
        raster_params=to_plain(config.raster), name=name, operating_threshold=operating, rasters_dir=rasters,
    )


@flow(name="evaluate_segmenter", validate_parameters=False)
def evaluate_segmenter_flow(scenes: Path, name: str, out: Path, plots: Path, config: Config,
                            align: bool = True, rasters: Path | None = None) -> dict:
    metrics = evaluate(scenes, name, out, plots, config, align, rasters)
    segmenter, raster = to_plain(config.segmenter), to_plain(config.raster)
    kind = {"geometric": "geometric", "hybrid": "hybrid", "tta": "maskrcnn+tta"}.get(name, "maskrcnn")
    aligned = name != "geometric" and align and bool((segmenter.get("align") or {}).get("enabled"))
    log_run(
        experiment="segmentation",
        run_name=f"evaluate-{name}" + ("" if align or name == "geometric" else "-unaligned"),
        params={"segmenter": kind, "mode": name if kind == "maskrcnn" else "multi", "raster": raster,
                "align": aligned, **({"tta": segmenter.get("tta")} if name in ("tta", "hybrid") else {})},
        metrics={k: v for k, v in metrics.items() if isinstance(v, (int, float))},
        artifacts=[out],
        tags={"comparison": "alignment" if not align else
              {"maskrcnn": "channels", "hybrid": "fill-in", "maskrcnn+tta": "test-time augmentation"}.get(kind, "baseline"),
              "segmenter": name, **scored_tags(config, name, aligned)},
    )
    return metrics


def scored_tags(config: Config, name: str, aligned: bool) -> dict[str, str]:
    """The checkpoint this evaluation scored (name, sha256, the training run that wrote it) and
    the ablation tags (the training run's channels and augmentation, plus the alignment)."""
    mode = EVALUATED[name][1]
    if mode is None:  # training-free
        return {}
    checkpoint = default_segmenter_checkpoint(config, mode=mode)
    return scored_checkpoint_tags(checkpoint, experiment="segmenter", channels=mode, align=aligned)


def main() -> None:
    p = stage_args(__doc__.splitlines()[0])
    p.add_argument("--scenes", type=Path, required=True)
    p.add_argument("--segmenter", choices=["multi", "single", "geometric", "hybrid", "tta"], required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--plots", type=Path, required=True)
    p.add_argument("--no-align", action="store_true",
                   help="do not turn levels onto their walls' axes (overrides segmenter.align.enabled)")
    p.add_argument("--rasters", type=Path, default=None,
                   help="the rasterize stage's output for --scenes (default: rasterise here)")
    args = p.parse_args()
    m = evaluate_segmenter_flow(
        args.scenes, args.segmenter, args.out, args.plots,
        load_config(args.params), not args.no_align, args.rasters,
    )
    print({k: m[k] for k in ("room_ap50", "transition_ap50") if k in m})


if __name__ == "__main__":
    run_stage(main)
