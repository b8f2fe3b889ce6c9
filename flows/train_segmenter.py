"""DVC stage ``train_segmenter@<mode>``: train the Mask R-CNN segmenter (multi or single channel).

    python -m flows.train_segmenter --scenes data/scenes --mode multi --out models/segmenter-compact-multi.pt

Reads params.yaml ``segmenter`` and ``raster``. Training is one task; its resumable state and
raster cache live in the work cache, so an interrupted ``dvc repro`` resumes from the last epoch.
The MLflow run is tagged with the ablation (``mode``).
"""

from __future__ import annotations

from pathlib import Path

from flows.common import WORK_CACHE, configure_environment, stage_args

configure_environment()

from prefect import flow, task

from questmaps.params import load_section
from questmaps.segment.train import train_from_params


@task(retries=0)
def train(scenes: Path, out: Path, mode: str, segmenter: dict, raster: dict) -> str:
    cache = WORK_CACHE / "train_segmenter" / mode
    path = train_from_params(
        scenes_dir=scenes, out=out, segmenter=segmenter, raster=raster, mode=mode,
        cache_dir=cache / "rasters",
        command=f"dvc repro train_segmenter@{mode}",
    )
    return str(path)


@flow(name="train_segmenter")
def train_segmenter_flow(scenes: Path, out: Path, mode: str, segmenter: dict, raster: dict) -> str:
    return train(scenes, out, mode, segmenter, raster)


def main() -> None:
    p = stage_args(__doc__.splitlines()[0])
    p.add_argument("--scenes", type=Path, required=True)
    p.add_argument("--mode", choices=["multi", "single"], required=True)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    seg = load_section(args.params, "segmenter")
    ras = load_section(args.params, "raster")
    print(train_segmenter_flow(args.scenes, args.out, args.mode, seg, ras))


if __name__ == "__main__":
    main()
