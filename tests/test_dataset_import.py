"""import_dataset and DatasetConfig: scene selection, splits, the scenes table, bad settings."""

from __future__ import annotations

import pyarrow.parquet as pq
import pytest

from questmaps.config import build_section
from questmaps.datasets.importer import (
    SCENES_SCHEMA,
    DatasetConfig,
    import_dataset,
    import_from_config,
)
from questmaps.errors import InputError
from questmaps.io.scene_folder import is_scene_folder
from tests.dataset_fixtures import write_mp3d_scan, write_s3d_scene


def test_config_defaults_and_checks():
    cfg = DatasetConfig()
    assert cfg.source == "synth" and isinstance(cfg.scenes, tuple)
    cfg = build_section(DatasetConfig, {"source": "structured3d", "root": "/data/s3d", "scenes": ["scene_00001"]},
                        key="dataset")
    assert cfg.scenes == ("scene_00001",)
    with pytest.raises(InputError, match="dataset.source must be one of"):
        DatasetConfig(source="replica")
    with pytest.raises(InputError, match="dataset.root is needed"):
        DatasetConfig(source="scannet")
    with pytest.raises(InputError, match=r"unknown key\(s\) dataset.densty"):
        build_section(DatasetConfig, {"densty": 3}, key="dataset")
    with pytest.raises(InputError, match="density must be > 0"):
        DatasetConfig(density=0)
    with pytest.raises(InputError, match="synth stage"):
        import_from_config(DatasetConfig())


def test_import_from_config_selects_scenes(tmp_path):
    write_s3d_scene(tmp_path / "s3d", "scene_00010", perspective=False)
    write_s3d_scene(tmp_path / "s3d", "scene_03000", perspective=False)
    cfg = DatasetConfig(source="structured3d", root=str(tmp_path / "s3d"), out=str(tmp_path / "out"),
                        scenes=("scene_03000",))
    rows = import_from_config(cfg, progress=False)
    assert [(r["scene_id"], r["split"]) for r in rows] == [("scene_03000", "val")]
    assert is_scene_folder(tmp_path / "out" / "scene_03000") and not (tmp_path / "out" / "scene_00010").exists()
    t = pq.read_table(tmp_path / "out" / "scenes.parquet")
    assert t.schema.equals(SCENES_SCHEMA)


def test_matterport_official_split(tmp_path):
    write_mp3d_scan(tmp_path / "mp", "2azQ1b91cZZ", frames=False)  # a val scan of the benchmark
    write_mp3d_scan(tmp_path / "mp", "mpA", frames=False)
    rows = import_dataset("matterport3d", tmp_path / "mp", tmp_path / "out", density=5, split="val", progress=False)
    assert [(r["scene_id"], r["split"]) for r in rows] == [("2azQ1b91cZZ", "val")]


def test_bad_kind_and_root(tmp_path):
    with pytest.raises(InputError, match="unknown dataset 'replica'"):
        import_dataset("replica", tmp_path, tmp_path / "out")
    with pytest.raises(InputError, match="Structured3D folder not found"):
        import_dataset("structured3d", tmp_path / "none", tmp_path / "out")


def test_summary_table(tmp_path):
    from rich.console import Console

    from questmaps.datasets.importer import summary_table

    write_s3d_scene(tmp_path / "s3d", "scene_00010", perspective=False)
    rows = import_dataset("structured3d", tmp_path / "s3d", tmp_path / "out", progress=False)
    console = Console(record=True, width=160)
    console.print(summary_table(rows))
    text = console.export_text()
    assert "1 scene(s) imported" in text and "scene_00010" in text and "doors" in text
