"""Frames for generated scene folders and datasets: rebuild, render, resume, refuse bare scans."""

from __future__ import annotations

import numpy as np
import pytest

from questmaps.errors import InputError
from questmaps.io.frames import iter_frames, read_frames_index
from questmaps.io.scene_folder import write_scene
from questmaps.scene import Scene
from questmaps.synth.generate import generate_dataset
from questmaps.synth.render import RenderConfig
from questmaps.synth.render_folders import (
    build_settings,
    render_dataset_frames,
    render_scene_folder,
)

TINY = RenderConfig(width=32, height=24, frames_per_room=2)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    generate_dataset(out, n_scenes=1, seed=11, min_rooms=3, max_rooms=4, heldout_styles=(),
                     difficulty={"points_target": 15_000}, threads=1, progress=False)
    return out


def test_dataset_frames_render_and_resume(dataset):
    assert build_settings(dataset) == {"min_rooms": 3, "max_rooms": 4, "two_storey_share": 0.15,
                                       "heldout_styles": ()}
    rows = render_dataset_frames(dataset, config=TINY, threads=1, progress=False)
    assert rows["rendered"].tolist() == [True]
    scene_dir = dataset / rows["scene_id"][0]
    index = read_frames_index(scene_dir)
    assert len(index.frames) == rows["n_frames"][0] > 0
    assert index.meta["settings"]["width"] == 32 and index.meta["house_seed"] == 11
    frames = list(iter_frames(scene_dir))
    assert frames[0].color.shape == (24, 32, 3)
    assert any((f.instances > 0).any() for f in frames)
    again = render_dataset_frames(dataset, config=TINY, threads=1, progress=False)
    assert again["rendered"].tolist() == [False]  # same settings: kept
    other = render_scene_folder(scene_dir, config=RenderConfig(width=40, height=30,
                                                               frames_per_room=1), threads=1,
                                progress=False)
    assert other["rendered"] and read_frames_index(scene_dir).frames[0].width == 40
    assert render_dataset_frames(dataset, config=TINY, splits=("nope",), progress=False).empty


def test_refuses_what_is_not_generated(tmp_path):
    bare = Scene(scene_id="scan", points=np.zeros((3, 3), np.float32))
    write_scene(bare, tmp_path / "scan")
    with pytest.raises(InputError, match="only be rendered for generated scenes"):
        render_scene_folder(tmp_path / "scan", config=TINY)
    with pytest.raises(InputError, match="no scenes.parquet"):
        render_dataset_frames(tmp_path, config=TINY)
    (tmp_path / "synth_params.json").write_text("{oops")
    with pytest.raises(InputError, match="not readable JSON"):
        build_settings(tmp_path)
