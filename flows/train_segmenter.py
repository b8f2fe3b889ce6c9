"""DVC stage ``train_segmenter@<mode>``: train the Mask R-CNN segmenter (multi or single channel).

    python -m flows.train_segmenter --scenes data/scenes --rasters data/rasters \
        --extra-scenes data/scenes-extra --extra-rasters data/rasters-extra --mode multi \
        --out models/segmenter-compact-multi.pt [--threads N]

Reads params.yaml ``segmenter`` and ``raster``. Trains on the ``train`` split of ``--scenes`` plus
every ``--extra-scenes`` dataset, validates on ``--scenes``' ``val`` split. ``--threads``: torch CPU
threads (on two cores one thread per training gives nearly the speed of two, so the multi- and
single-channel trainings can run side by side). Training is one task. Its resumable state lives
beside the checkpoint (``<out>.state.pt``, not tracked), so an interrupted ``dvc repro`` resumes
from the last epoch; a state left by other settings is set aside and training starts over. The
level rasters are read from the rasterize stage's outputs (``--rasters`` for ``--scenes``,
``--extra-rasters`` for each ``--extra-scenes``, in the same order); without them they are
computed and cached in the work cache (``work/cache/train_segmenter/<mode>/rasters``).
The MLflow run is tagged with the ablation (``mode``).
"""

from __future__ import annotations

from pathlib import Path

from flows.common import WORK_CACHE, configure_environment, run_stage, stage_args

configure_environment()

from prefect import flow, task

from questmaps.config import Config, RasterConfig, SegmenterConfig, load_config
from questmaps.errors import InputError
from questmaps.segment.maskrcnn.train import train_from_config


def training_settings(config: Config) -> SegmenterConfig:
    """The segmenter keys training reads, each named (dvc.yaml's train_segmenter lists exactly
    these; inference settings such as tta or align do not retrain a model). The channel mode
    comes from the command line."""
    return SegmenterConfig(
        profile=config.segmenter.profile, image_size=config.segmenter.image_size,
        max_cell_m=config.segmenter.max_cell_m, epochs=config.segmenter.epochs,
        batch_size=config.segmenter.batch_size, lr=config.segmenter.lr,
        warmup_steps=config.segmenter.warmup_steps, seed=config.segmenter.seed,
        augment=config.segmenter.augment, time_limit_s=config.segmenter.time_limit_s,
        score_threshold=config.segmenter.score_threshold, profiles=config.segmenter.profiles,
    )


@task(retries=0)
def train(scenes: Path, out: Path, mode: str, segmenter: SegmenterConfig, raster: RasterConfig, extra: list[Path],
          threads: int | None, rasters: dict[Path, Path] | None = None) -> str:
    cache = WORK_CACHE / "train_segmenter" / mode
    path = train_from_config(
        scenes_dir=scenes, out=out, segmenter=segmenter, raster=raster, mode=mode,
        extra_scenes_dirs=extra, cache_dir=cache / "rasters", num_threads=threads, stale_state="restart",
        command=f"dvc repro train_segmenter@{mode}", rasters=rasters,
    )
    return str(path)


def raster_folders(scenes: Path, rasters: Path | None, extra: list[Path], extra_rasters: list[Path]) -> dict[Path, Path]:
    """Dataset folder -> its rasterize output, for the datasets whose rasters are given."""
    if extra_rasters and len(extra_rasters) != len(extra):
        raise InputError(f"{len(extra_rasters)} --extra-rasters for {len(extra)} --extra-scenes", extra_rasters[0])
    pairs = ([(scenes, rasters)] if rasters is not None else []) + list(zip(extra, extra_rasters))
    return {s: r for s, r in pairs}


@flow(name="train_segmenter", validate_parameters=False)
def train_segmenter_flow(scenes: Path, out: Path, mode: str, segmenter: SegmenterConfig, raster: RasterConfig,
                         extra: list[Path] | None = None, threads: int | None = None,
                         rasters: dict[Path, Path] | None = None) -> str:
    return train(scenes, out, mode, segmenter, raster, list(extra or []), threads, rasters)


def main() -> None:
    p = stage_args(__doc__.splitlines()[0])
    p.add_argument("--scenes", type=Path, required=True)
    p.add_argument("--mode", choices=["multi", "single"], required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--extra-scenes", type=Path, action="append", default=[],
                   help="another dataset whose train scenes are added (repeatable)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    p.add_argument("--rasters", type=Path, default=None, help="the rasterize stage's output for --scenes")
    p.add_argument("--extra-rasters", type=Path, action="append", default=[],
                   help="the rasterize stage's output for each --extra-scenes (same order)")
    args = p.parse_args()
    config = load_config(args.params)
    rasters = raster_folders(args.scenes, args.rasters, args.extra_scenes, args.extra_rasters)
    print(train_segmenter_flow(args.scenes, args.out, args.mode, training_settings(config), config.raster,
                               args.extra_scenes, args.threads, rasters))


if __name__ == "__main__":
    run_stage(main)
