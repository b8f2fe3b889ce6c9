"""DVC stage ``rasterize``: {D, O_ceiling, O_floor} rasters and previews, one Prefect task per scene.

    python -m flows.rasterize --scenes data/scenes --out data/rasters [--params params.yaml]

Reads params.yaml ``raster``. A scene's rasters are computed into the work cache, keyed by the
scene's contents, the raster parameters and the code (``flows.common.completed_work``), then
linked into ``--out``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from flows.common import (
    WORK_CACHE,
    code_fingerprint,
    completed_work,
    configure_environment,
    link_tree,
    run_stage,
    stage_args,
    work_key,
)

configure_environment()

import pandas as pd
from prefect import flow, task
from prefect.cache_policies import NO_CACHE

from questmaps.config import load_config, to_plain
from questmaps.errors import InputError
from questmaps.io.atomic import atomic_path
from questmaps.raster.scenes import rasterize_dataset
from questmaps.scaleout import scene_task_runner


def scene_fingerprint(scene_dir: Path) -> str:
    """What a scene's rasters depend on: the content of its scene.json and of its points file
    (a changed cloud of the same size is a new fingerprint)."""
    h = hashlib.sha256((scene_dir / "scene.json").read_bytes())
    with open(scene_dir / "points.npz", "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)
    return h.hexdigest()[:16]


@task(cache_policy=NO_CACHE, retries=1)
def rasterize_one(scene_dir: str, raster: dict, work: str) -> list[dict]:
    """One scene folder's rasters in the work folder ``work`` (reused when complete); the index
    rows of its levels."""
    def produce(tmp: Path) -> dict:
        df = rasterize_dataset(scene_dir, out=tmp / "result", preview=True, **raster)
        return {"rows": df.to_dict("records")}

    return completed_work(Path(work), produce)["rows"]


@flow(name="rasterize", task_runner=scene_task_runner(max_workers=2))
def rasterize_flow(scenes: Path, out: Path, raster: dict) -> int:
    dirs = sorted(p for p in scenes.iterdir() if (p / "scene.json").is_file())
    if not dirs:
        raise InputError("no scene folders inside", scenes)
    code = code_fingerprint("flows.rasterize")
    jobs = []
    for d in dirs:
        work = WORK_CACHE / "rasterize" / work_key(scene_fingerprint(d), raster, code)
        jobs.append((d, work, rasterize_one.submit(str(d), raster, str(work))))
    rows: list[dict] = []
    out.mkdir(parents=True, exist_ok=True)
    for d, work, fut in jobs:
        rows.extend(fut.result())
        link_tree(work / "result" / d.name, out / d.name)
    with atomic_path(out / "rasters.parquet") as tmp:
        pd.DataFrame(rows).to_parquet(tmp, index=False)
    return len(dirs)


def main() -> None:
    p = stage_args(__doc__.splitlines()[0])
    p.add_argument("--scenes", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    n = rasterize_flow(args.scenes, args.out, to_plain(load_config(args.params).raster))
    print(f"rasterize: {n} scenes into {args.out}")


if __name__ == "__main__":
    run_stage(main)
