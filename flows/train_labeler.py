"""DVC stage ``train_labeler@<variant>``: train one room-labeler variant or baseline.

    python -m flows.train_labeler --scenes data/scenes --variant contrastive --out models/trained/labeler-contrastive.pt

Reads params.yaml ``labeler``. Every variant of one seed is trained on the same rooms and
captions (the train-split scene rooms plus ``extra_rooms`` furnished rooms), so the matrix is a
fair comparison. One task per variant; the MLflow run is tagged with the variant.
"""

from __future__ import annotations

from pathlib import Path

from flows.common import configure_environment, run_stage, stage_args

configure_environment()

from prefect import flow, task

from questmaps.config import LabelerConfig, load_config
from questmaps.label.registry import TRAINED_VARIANTS
from questmaps.label.train import train_from_config


@task(retries=0)
def train(scenes: Path, out: Path, variant: str, labeler: LabelerConfig, objects: Path | None = None) -> str:
    return str(train_from_config(labeler, scenes_dir=scenes, out=out, overrides={"variant": variant},
                                 objects_dir=objects))


@flow(name="train_labeler", validate_parameters=False)
def train_labeler_flow(scenes: Path, out: Path, variant: str, labeler: LabelerConfig,
                       objects: Path | None = None) -> str:
    return train(scenes, out, variant, labeler, objects)


def main() -> None:
    p = stage_args(__doc__.splitlines()[0])
    p.add_argument("--scenes", type=Path, required=True)
    p.add_argument("--variant", choices=list(TRAINED_VARIANTS), required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--objects", type=Path, default=None,
                   help="the object_map stage's output: train on the fused objects instead of the GT ones")
    args = p.parse_args()
    print(train_labeler_flow(args.scenes, args.out, args.variant, load_config(args.params).labeler, args.objects))


if __name__ == "__main__":
    run_stage(main)
