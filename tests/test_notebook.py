"""The walkthrough notebook runs top to bottom (with nbclient) and is stored without outputs."""

import os
from pathlib import Path

import nbformat
import pytest

NOTEBOOK = Path(__file__).resolve().parent.parent / "notebooks" / "walkthrough.ipynb"


def test_notebook_is_stored_without_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(not c.outputs and c.execution_count is None for c in code)


@pytest.mark.slow
def test_notebook_executes(tmp_path, monkeypatch):
    from nbclient import NotebookClient

    monkeypatch.setenv("QUESTMAPS_WALKTHROUGH_OUT", str(tmp_path / "walk"))
    monkeypatch.setenv("QUESTMAPS_WALKTHROUGH_POINTS", "150000")  # small scan: the test stays fast
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(
        nb,
        timeout=300,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOK.parent)}},
    ).execute()
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"
    ]
    assert not errors
    # the notebook maps with the same system as `questmaps map` (the same config, one builder)
    from questmaps.config import load_config
    from questmaps.segment.build import build_segmenter, default_segmenter_checkpoint
    from questmaps.topomap import read_bundle_meta

    config = load_config()
    if default_segmenter_checkpoint(config).is_file():
        expected = build_segmenter(config).describe()
        assert read_bundle_meta(tmp_path / "walk" / "bundle")["segmenter_model"] == expected
    assert (tmp_path / "walk" / "bundle" / "overview.png").is_file()
    assert (tmp_path / "walk" / "heatmap_cook.png").stat().st_size > 10_000
    assert os.listdir(tmp_path / "walk" / "bundle")
