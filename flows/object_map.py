"""DVC stage ``object_map``: the 3D object map of every scene from posed RGB-D frames.

    python -m flows.object_map --scenes data/scenes --out data/objects [--splits test]

One Prefect task per scene: frames are rendered by ray casting along a walk through every room
(params.yaml ``frames``; an imported scene's own ``frames/`` are used instead), masks and features
come from ``detections`` and the ConceptGraphs-style fusion from ``object_map``. Each scene gets
``<out>/<scene_id>/objects.parquet`` (and ``object_points.npz``), the objects table
``questmaps map --objects`` reads; ``<out>/object_maps.parquet`` indexes them (objects, frames,
seconds per scene). The tasks run on the Dask scheduler at ``QUESTMAPS_DASK_SCHEDULER`` when set
(``questmaps.scaleout``), else on two local threads.

The one cache is the content-addressed work folder ``work/cache/object_map/<key>/``: the key
hashes the scene's files, the settings and the code, a scene is written there under a temporary
name and renamed when complete, so a killed run resumes with the scenes not yet done and a deleted
cache only causes recomputation. The rendered frames are removed once fused (``--keep-frames``
keeps them).
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

from flows.common import (
    WORK_CACHE,
    code_fingerprint,
    completed_work,
    configure_environment,
    content_hash,
    link_tree,
    run_stage,
    stage_args,
    work_key,
)

configure_environment()

import pandas as pd
from prefect import flow, task
from prefect.cache_policies import NO_CACHE

from questmaps.config import Config, load_config, to_plain
from questmaps.errors import InputError
from questmaps.io.atomic import atomic_path
from questmaps.scaleout import scene_task_runner

STAGE = "object_map"


def scenes_of(scenes: Path, splits: tuple[str, ...] | None) -> list[Path]:
    """The scene folders of ``splits`` (all when None) in ``scenes/scenes.parquet`` order."""
    table = scenes / "scenes.parquet"
    if not table.is_file():
        raise InputError("no scenes.parquet (run the synth stage first)", scenes)
    df = pd.read_parquet(table, columns=["scene_id", "split"])
    if splits:
        df = df[df["split"].isin(list(splits))]
    dirs = [scenes / s for s in df["scene_id"]]
    missing = [d for d in dirs if not (d / "scene.json").is_file()]
    if missing:
        raise InputError("scene of scenes.parquet has no scene folder", missing[0])
    return dirs


def map_one_scene(scene_dir: Path, work: Path, config: Config, *, keep_frames: bool) -> dict:
    """Frames (rendered, or the scene's own) -> object map, written into ``work``; its index row."""
    from questmaps.io.frames_index import has_frames
    from questmaps.objects.export import object_map_for_folder
    from questmaps.synth.render_folders import build_settings, render_scene_folder

    start = time.perf_counter()
    view = work / "scene"  # the scene's description beside frames of its own
    view.mkdir(parents=True)
    (work / "result").mkdir()
    for f in scene_dir.iterdir():  # its description (rooms, objects, levels), not its cloud or frames
        if f.is_file() and f.name != "points.npz":
            shutil.copy2(f, view / f.name)
    if has_frames(scene_dir):
        frames = scene_dir / "frames"
        rendered = False
    else:
        frames = view / "frames"
        render_scene_folder(scene_dir, config=config.frames, build=build_settings(scene_dir.parent),
                            threads=1, progress=False, frames_dir=frames)
        rendered = True
    if frames.parent != view:
        (view / "frames").symlink_to(frames.resolve(), target_is_directory=True)
    scan = None  # the scene's cloud, which the frames are registered against
    if config.object_map.refine_poses and config.object_map.register_to_scan:
        from questmaps.io.scene_folder import read_scene

        scan = read_scene(scene_dir).points
    res = object_map_for_folder(view, config=config.object_map, detect=config.detections,
                                out=work / "result" / "objects.parquet", progress=False, reference_points=scan,
                                runtime=config.map.runtime)
    if rendered and not keep_frames:
        shutil.rmtree(frames)
    shutil.rmtree(view)
    return {"scene_id": scene_dir.name, "objects": len(res.records), "frames": res.frames.read,
            "rendered": rendered, "seconds": round(time.perf_counter() - start, 2)}


@task(cache_policy=NO_CACHE, retries=1)
def object_map_task(scene_dir: str, key: str, config: Config, keep_frames: bool) -> dict:
    """One scene's object map in the work cache (reused when complete)."""
    return completed_work(WORK_CACHE / STAGE / key,
                          lambda tmp: map_one_scene(Path(scene_dir), tmp, config, keep_frames=keep_frames))


def scene_key(scene_dir: Path, config: Config, code: str) -> str:
    """What a scene's object map depends on: its description files (scene.json, rooms, objects;
    the frames index when it has frames of its own), the house-building settings of its dataset, the frames/detections/object_map
    settings and the code."""
    files = sorted(f for f in scene_dir.iterdir() if f.is_file() and f.name != "points.npz")
    files += [scene_dir.parent / "synth_params.json", scene_dir / "frames" / "frames.json"]
    return work_key(content_hash([f for f in files if f.is_file()]), to_plain(config.frames),
                    to_plain(config.detections), to_plain(config.object_map), code)


@flow(name="object_map", validate_parameters=False, task_runner=scene_task_runner(max_workers=2))
def object_map_flow(scenes: Path, out: Path, config: Config, splits: tuple[str, ...] | None = ("test",),
                    keep_frames: bool = False) -> int:
    dirs = scenes_of(scenes, splits)
    code = code_fingerprint("flows.object_map")
    keys = [scene_key(d, config, code) for d in dirs]
    futures = [object_map_task.submit(str(d), k, config, keep_frames) for d, k in zip(dirs, keys)]
    rows = [f.result() for f in futures]
    out.mkdir(parents=True, exist_ok=True)
    for d, k in zip(dirs, keys):
        link_tree(WORK_CACHE / STAGE / k / "result", out / d.name)
    with atomic_path(out / "object_maps.parquet") as tmp:
        pd.DataFrame(rows).to_parquet(tmp, index=False)
    return len(rows)


def main() -> None:
    p = stage_args(__doc__.splitlines()[0])
    p.add_argument("--scenes", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--splits", nargs="*", default=["test"], help="splits of scenes.parquet (none: all)")
    p.add_argument("--keep-frames", action="store_true", help="keep the rendered frames in the work cache")
    args = p.parse_args()
    n = object_map_flow(args.scenes, args.out, load_config(args.params), tuple(args.splits) or None,
                        args.keep_frames)
    print(f"object_map: {n} scenes into {args.out}")


if __name__ == "__main__":
    run_stage(main)
