"""The typed configuration: strict loading, packaged defaults, one builder for every entry point."""

from __future__ import annotations

import pytest
import yaml

from questmaps.config import (
    REPO_PARAMS,
    GeometricConfig,
    default_config,
    flatten,
    load_config,
)
from questmaps.errors import InputError


def test_defaults_are_the_repository_params():
    # An installed package (no params.yaml next to it) behaves as the repository checkout.
    assert load_config(REPO_PARAMS) == default_config()


def test_errors_name_the_file_and_the_key(tmp_path):
    p = tmp_path / "p.yaml"
    p.write_text("a: [1, 2\n")
    with pytest.raises(InputError, match="p.yaml.*invalid YAML"):
        load_config(p)
    with pytest.raises(InputError, match="not found"):
        load_config(tmp_path / "missing.yaml")
    p.write_text("- 1\n")
    with pytest.raises(InputError, match="mapping"):
        load_config(p)
    cases = {
        "nonsense: {a: 1}": "unknown section",
        "raster: {cell: fine}": "raster.cell: expected a number",
        "raster: {cel: 0.05}": "raster.cel",
        "segmenter: {tta: {enabled: 1}}": "segmenter.tta.enabled: expected true/false",
        "segmenter: {epochs: 2.5}": "segmenter.epochs: expected an integer",
        "segmenter: {mode: rgb}": "segmenter.mode",
        "raster: {ceiling_slice: [0.7]}": "raster.ceiling_slice: expected 2 values",
        "synth: {difficulty: {noise_sigma: [0.1, x]}}": "synth.difficulty.noise_sigma",
        "map: {segmenter: magic}": "map.segmenter",
        "raster: 3": "raster must be a mapping",
    }
    for text, message in cases.items():
        p.write_text(text + "\n")
        with pytest.raises(InputError, match=message) as info:
            load_config(p)
        assert "p.yaml" in str(info.value), text


def test_sections_are_typed_and_partial_files_keep_defaults(tmp_path):
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump({"raster": {"cell": 0.1, "ceiling_slice": [0.6, 0.8]},
                                 "segmenter": {"time_limit_s": None, "geometric": {"door_width_m": [0.6, 2]}}}))
    cfg = load_config(p)
    assert cfg.raster.cell == 0.1 and cfg.raster.ceiling_slice == (0.6, 0.8)
    assert cfg.raster.padding_m == default_config().raster.padding_m
    assert cfg.segmenter.time_limit_s is None
    assert cfg.segmenter.geometric == GeometricConfig(door_width_m=(0.6, 2.0))
    assert cfg.source == p
    plain = cfg.to_dict()
    assert plain["raster"]["ceiling_slice"] == [0.6, 0.8]
    assert flatten(plain)["segmenter.tta.enabled"] is True


def test_empty_file_is_all_defaults(tmp_path):
    p = tmp_path / "p.yaml"
    p.write_text("")
    assert load_config(p) == default_config()


def test_map_scene_without_arguments_builds_what_the_cli_builds(tmp_path, monkeypatch):
    """``map_scene(path)`` with no config and ``questmaps map`` describe the same segmenter."""
    from synth_fixtures import two_room_scene
    from typer.testing import CliRunner

    from questmaps.cli import app
    from questmaps.io.scene_folder import write_scene
    from questmaps.pipeline import map_scene
    from questmaps.segment.build import build_segmenter, default_segmenter_checkpoint

    cfg = load_config()
    if not default_segmenter_checkpoint(cfg).is_file():
        pytest.skip("no shipped segmenter checkpoint")
    folder = write_scene(two_room_scene(points_target=40_000), tmp_path / "scene")
    api = map_scene(folder, out=tmp_path / "api", progress=False, pictures=False)
    res = CliRunner().invoke(app, ["map", str(folder), "--out", str(tmp_path / "cli"), "--no-pictures"])
    assert res.exit_code == 0, res.output
    from questmaps.topomap import read_bundle_meta

    assert read_bundle_meta(tmp_path / "cli")["segmenter_model"] == api.segmenter
    assert api.segmenter == build_segmenter(cfg).describe()
    assert "test-time augmentation x4, turned onto the walls' axes" in api.segmenter
