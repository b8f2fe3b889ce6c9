"""`questmaps map` and `questmaps query` from the command line, including the user errors."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from synth_fixtures import two_room_scene
from typer.testing import CliRunner

from questmaps.cli import app
from questmaps.io.scene_folder import write_scene

runner = CliRunner()


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli")
    folder = write_scene(two_room_scene(points_target=30_000), tmp / "scene")
    objs = tmp / "objects.parquet"
    cents = np.array([[1, 1, 0.5], [2, 2, 0.5], [5, 1, 0.9], [6, 2, 0.9]], np.float32)
    pq.write_table(
        pa.table(
            {
                "centroid": pa.FixedSizeListArray.from_arrays(pa.array(cents.reshape(-1)), 3),
                "caption": ["bed", "nightstand", "kitchen sink", "oven"],
            }
        ),
        objs,
    )
    res = runner.invoke(
        app,
        [
            "map",
            str(folder),
            "--out",
            str(tmp / "bundle"),
            "--segmenter",
            "gt",
            "--objects",
            str(objs),
        ],
    )
    assert res.exit_code == 0, res.output
    assert "doorways" in res.output and "labeler" in res.output
    return tmp / "bundle"


def test_query_json_and_route(bundle, tmp_path):
    res = runner.invoke(
        app,
        [
            "query",
            str(bundle),
            "a place to cook",
            "--json",
            "--top-k",
            "2",
            "--from",
            "0",
            "--heatmap",
            str(tmp_path / "h.png"),
            "--ply",
            str(tmp_path / "q.ply"),
        ],
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["rooms"][0]["room_id"] == 1 and len(out["rooms"]) == 2
    assert out["rooms"][0]["objects"][0]["caption"] in ("oven", "kitchen sink")
    assert out["route"]["rooms"] == [0, 1] and out["route"]["transitions"] == [0]
    assert (tmp_path / "h.png").stat().st_size > 10_000 and (tmp_path / "q.ply").is_file()


def test_query_table(bundle):
    res = runner.invoke(app, ["query", str(bundle), "somewhere to sleep"])
    assert res.exit_code == 0 and "bed" in res.stdout and "score" in res.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["query", "{missing}", "oven"], "no map bundle"),
        (["query", "{bundle}", "  "], "query is empty"),
        (["query", "{bundle}", "oven", "--from", "attic"], "no room is called 'attic'"),
        (["query", "{bundle}", "oven", "--from", "17"], "no room 17"),
        (["map", "{missing}", "--out", "{missing}_out"], "input not found"),
    ],
)
def test_user_errors_exit_2_without_traceback(bundle, tmp_path, args, message):
    args = [a.format(bundle=bundle, missing=tmp_path / "missing") for a in args]
    res = runner.invoke(app, args)
    assert res.exit_code == 2 and message in res.output and "Traceback" not in res.output


def test_foreign_schema_and_no_embeddings(bundle, tmp_path):
    import shutil

    other = tmp_path / "other"
    shutil.copytree(bundle, other)
    doc = json.loads((other / "bundle.json").read_text())
    (other / "bundle.json").write_text(json.dumps({**doc, "schema_version": "2.1"}))
    res = runner.invoke(app, ["query", str(other), "oven"])
    assert res.exit_code == 2 and "schema version '2.1' is not supported" in res.output

    folder = write_scene(two_room_scene(points_target=20_000), tmp_path / "bare")
    res = runner.invoke(
        app,
        ["map", str(folder), "--out", str(tmp_path / "b2"), "--segmenter", "gt", "--no-pictures"],
    )
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["query", str(tmp_path / "b2"), "oven"])
    assert res.exit_code == 0  # the fixture's one table labels room 0
    (tmp_path / "b3").mkdir()
    res = runner.invoke(
        app,
        [
            "map",
            str(folder / "points.npz"),
            "--out",
            str(tmp_path / "b3" / "m"),
            "--segmenter",
            "geometric",
        ],
    )
    assert res.exit_code == 0 and "no objects:" in res.output
    res = runner.invoke(app, ["query", str(tmp_path / "b3" / "m"), "oven"])
    assert res.exit_code == 2 and "no room has an embedding" in res.output


def test_millimetre_clouds_are_refused_unless_units_say_so(tmp_path):
    scene = two_room_scene(points_target=30_000)
    cloud = tmp_path / "scan_mm.npy"
    np.save(cloud, scene.points * 1000.0)
    res = runner.invoke(app, ["map", str(cloud), "--out", str(tmp_path / "b"), "--segmenter", "geometric"])
    assert res.exit_code == 2 and "--units mm" in res.output and "scan_mm.npy" in res.output
    assert not (tmp_path / "b").exists()
    res = runner.invoke(app, ["map", str(cloud), "--out", str(tmp_path / "b"), "--segmenter", "geometric",
                              "--units", "mm", "--no-pictures"])
    assert res.exit_code == 0, res.output
    assert json.loads((tmp_path / "b" / "bundle.json").read_text())["counts"]["rooms"] >= 1
