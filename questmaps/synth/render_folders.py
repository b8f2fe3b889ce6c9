"""Frames for generated scene folders: one scene, or every scene of a generated dataset.

A scene folder's house is rebuilt from its seed and style with the builder settings of its
dataset (``../synth_params.json``: min_rooms, max_rooms, two_storey_share, heldout_styles) and
checked against the scene's rooms. ``frames.json`` records the render settings in its ``meta``;
a folder whose frames were made with the same settings is kept, so a rerun resumes.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import pandas as pd
from rich.progress import track

from questmaps.errors import InputError
from questmaps.io.frames import has_frames, read_frames_index, write_frames
from questmaps.io.scene_folder import read_scene
from questmaps.synth.render import RenderConfig, house_for_scene, render_house_frames

RENDERER = "questmaps.synth.render"
_BUILD_KEYS = ("min_rooms", "max_rooms", "two_storey_share", "heldout_styles")


def build_settings(dataset: str | Path) -> dict:
    """The ``house_for_scene`` keyword arguments recorded in ``dataset/synth_params.json``
    (empty when there is no such file: the builder defaults)."""
    path = Path(dataset) / "synth_params.json"
    if not path.is_file():
        return {}
    try:
        settings = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise InputError(f"not readable JSON ({e})", path) from None
    out = {k: settings[k] for k in _BUILD_KEYS if k in settings}
    if "heldout_styles" in out:
        out["heldout_styles"] = tuple(out["heldout_styles"])
    return out


def _render_meta(config: RenderConfig, seed: int) -> dict:
    return {"renderer": RENDERER, "house_seed": int(seed), "settings": dataclasses.asdict(config)}


def _up_to_date(frames_dir: Path, meta: dict) -> bool:
    if not has_frames(frames_dir):
        return False
    try:
        old = read_frames_index(frames_dir).meta
    except InputError:
        return False
    return json.loads(json.dumps(old)) == json.loads(json.dumps(meta))


def render_scene_folder(
    scene_dir: str | Path,
    *,
    config: RenderConfig | None = None,
    build: dict | None = None,
    threads: int = 0,
    progress: bool = True,
    force: bool = False,
    frames_dir: str | Path | None = None,
) -> dict:
    """Render ``scene_dir/frames`` for a generated scene folder (kept if already up to date).

    build: ``house_for_scene`` arguments; default: those of the scene's dataset
    (``scene_dir/../synth_params.json``). frames_dir: where the frames go instead (a folder
    outside the scene folder, e.g. a pipeline stage's own output). Returns a row: scene_id,
    n_frames, seconds, rendered.
    """
    config = RenderConfig() if config is None else config
    scene_dir = Path(scene_dir)
    frames_dir = scene_dir / "frames" if frames_dir is None else Path(frames_dir)
    scene = read_scene(scene_dir, load_points=False)
    if "seed" not in scene.meta:
        raise InputError("frames can only be rendered for generated scenes (no seed in "
                         "scene.json meta)", scene_dir / "scene.json")
    meta = _render_meta(config, int(scene.meta["seed"]))
    if not force and _up_to_date(frames_dir, meta):
        n = len(read_frames_index(frames_dir).frames)
        return {"scene_id": scene.scene_id, "n_frames": n, "seconds": 0.0, "rendered": False}
    start = time.perf_counter()
    house = house_for_scene(scene, **(build_settings(scene_dir.parent) if build is None else build))
    kwargs = dataclasses.asdict(config)
    depth_scale = kwargs.pop("depth_scale")
    count = 0

    def counted():
        nonlocal count
        for frame in render_house_frames(house, threads=threads, progress=progress, **kwargs):
            count += 1
            yield frame

    write_frames(frames_dir, counted(), depth_scale=depth_scale, meta=meta)
    return {"scene_id": scene.scene_id, "n_frames": count,
            "seconds": round(time.perf_counter() - start, 3), "rendered": True}


def render_dataset_frames(
    dataset: str | Path,
    *,
    config: RenderConfig | None = None,
    splits: tuple[str, ...] | None = None,
    threads: int = 0,
    progress: bool = True,
) -> pd.DataFrame:
    """Render the frames of every scene of a generated dataset (``dataset/scenes.parquet``),
    or of the scenes in ``splits``; returns one row per scene (see ``render_scene_folder``)."""
    config = RenderConfig() if config is None else config
    dataset = Path(dataset)
    table_path = dataset / "scenes.parquet"
    if not table_path.is_file():
        raise InputError("no scenes.parquet (not a generated dataset)", dataset)
    scenes = pd.read_parquet(table_path, columns=["scene_id", "split"])
    if splits is not None:
        scenes = scenes[scenes["split"].isin(list(splits))]
    build = build_settings(dataset)
    rows = [
        render_scene_folder(dataset / sid, config=config, build=build, threads=threads,
                            progress=False)
        for sid in track(list(scenes["scene_id"]), description="render frames",
                         disable=not progress)
    ]
    return pd.DataFrame(rows, columns=["scene_id", "n_frames", "seconds", "rendered"])
