"""`questmaps map-many`: a folder of scans mapped on a Dask LocalCluster, resumed, its bad input;
the DVC stages' per-scene flows on a Dask scheduler."""

from __future__ import annotations

import json
import shutil
import socket

import pyarrow.parquet as pq
import pytest
from synth_fixtures import two_room_scene
from typer.testing import CliRunner

from questmaps.cli import app
from questmaps.config import load_config
from questmaps.errors import InputError
from questmaps.io.scene_folder import write_scene
from questmaps.pipeline.many import STAMP, MapOptions, is_finished, list_scans

runner = CliRunner()
GT = MapOptions(segmenter="gt", pictures=False)  # fast: ground-truth rooms, no figures


@pytest.fixture(scope="module")
def harness():
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=240):
        yield


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    root = tmp_path_factory.mktemp("scans")
    for i in range(3):
        write_scene(two_room_scene(points_target=12_000, seed=i), root / f"scan{i}")
    return root


def test_a_missing_or_empty_folder_is_one_line_and_non_zero(tmp_path):
    for folder, message in ((tmp_path / "nowhere", "scans folder not found"), (tmp_path, "no scans inside")):
        res = runner.invoke(app, ["map-many", str(folder), "--out", str(tmp_path / "maps")])
        assert res.exit_code == 2, res.output
        assert message in res.output and "Traceback" not in res.output
        assert len(res.output.strip().splitlines()) == 1
    (tmp_path / "a" / "scene.json").parent.mkdir()
    (tmp_path / "a" / "scene.json").write_text("{}")
    (tmp_path / "a.ply").write_text("ply")
    with pytest.raises(InputError, match="same bundle 'a'"):
        list_scans(tmp_path)


def test_an_unreachable_scheduler_is_named(tmp_path, scans):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    res = runner.invoke(app, ["map-many", str(scans), "--out", str(tmp_path), "--scheduler", f"tcp://127.0.0.1:{port}"])
    assert res.exit_code == 2 and f"tcp://127.0.0.1:{port} is not reachable" in res.output


def test_map_many_on_a_local_cluster_then_resume(harness, scans, tmp_path):
    from questmaps.pipeline.many_flow import map_many

    config = load_config()
    out = tmp_path / "maps"
    first = map_many(scans, out, config=config, options=GT, workers=2, processes=False, progress=False)
    assert first.engine == "dask LocalCluster of 2 workers (threads)"
    assert [(r.scan, r.status, r.rooms, r.doorways) for r in first.rows] == [
        (f"scan{i}", "mapped", 2, 1) for i in range(3)], [r.error for r in first.rows]
    for i in range(3):
        assert (out / f"scan{i}" / "bundle.json").is_file() and (out / f"scan{i}" / STAMP).is_file()
    # the same bundle as `questmaps map` writes
    from questmaps.pipeline import map_scene

    map_scene(scans / "scan1", out=tmp_path / "one", config=config, segmenter="gt", pictures=False, progress=False)
    for table in ("rooms", "transitions", "objects"):
        assert pq.read_table(tmp_path / "one" / f"{table}.parquet").equals(
            pq.read_table(out / "scan1" / f"{table}.parquet")), table

    # Second run (the command, scans one after another): every finished bundle is skipped.
    res = runner.invoke(app, ["map-many", str(scans), "--out", str(out), "--workers", "1", "--segmenter", "gt",
                              "--no-pictures"])
    assert res.exit_code == 0, res.output
    assert res.output.count("│ skipped") == 3 and "3 skipped" in res.output and "nothing to map" in res.output

    # A bundle without its stamp (the run was killed after the bundle), a damaged one, the
    # temporary folder of a killed write, a changed scan, a broken scan.
    (out / "scan0" / STAMP).unlink()
    rooms = out / "scan1" / "rooms.parquet"
    rooms.write_bytes(rooms.read_bytes()[:10])
    (out / ".scan2.k1ll3d.tmp").mkdir()
    scene = scans / "scan2" / "scene.json"
    scene.write_text(json.dumps(json.loads(scene.read_text()), indent=3))
    broken = scans / "scan3"
    shutil.copytree(scans / "scan0", broken)
    (broken / "points.npz").write_bytes(b"not a npz")
    try:
        again = map_many(scans, out, config=config, options=GT, workers=2, processes=False, progress=False)
    finally:
        shutil.rmtree(broken)
    status = {r.scan: r.status for r in again.rows}
    assert status == {"scan0": "mapped", "scan1": "mapped", "scan2": "mapped", "scan3": "failed"}, again.rows
    assert "points.npz" in again.rows[3].error and again.failed == 1
    assert not (out / ".scan2.k1ll3d.tmp").exists()
    key_hash = json.loads((out / "scan1" / STAMP).read_text())["inputs_hash"]
    assert is_finished(out / "scan1", key_hash) and not is_finished(out / "scan1", "other")

    # A failing scan makes the command exit non-zero after the others finished.
    shutil.copytree(scans / "scan0", broken)
    (broken / "points.npz").write_bytes(b"not a npz")
    try:
        res = runner.invoke(app, ["map-many", str(scans), "--out", str(out), "--workers", "1", "--segmenter", "gt",
                                  "--no-pictures"])
    finally:
        shutil.rmtree(broken)
    assert res.exit_code == 1 and "│ failed" in res.output and res.output.count("│ skipped") == 3, res.output


def test_stage_flows_use_the_scheduler_in_the_environment(harness, tmp_path, monkeypatch):
    from distributed import LocalCluster
    from prefect_dask import DaskTaskRunner

    import flows.rasterize as fr
    from questmaps.config import to_plain
    from questmaps.scaleout import SCHEDULER_ENV, scene_task_runner

    for seed in (5, 6):  # the stage names rasters by scene id: folders named so too
        write_scene(two_room_scene(points_target=8_000, seed=seed), tmp_path / "scenes" / f"two_room_{seed}")
    monkeypatch.setattr(fr, "WORK_CACHE", tmp_path / "cache")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp",
                      dashboard_address=None) as cluster:
        monkeypatch.setenv(SCHEDULER_ENV, cluster.scheduler_address)
        runner_ = scene_task_runner()
        assert isinstance(runner_, DaskTaskRunner) and runner_.address == cluster.scheduler_address
        n = fr.rasterize_flow.with_options(task_runner=runner_)(
            tmp_path / "scenes", tmp_path / "rasters", to_plain(load_config().raster))
    assert n == 2 and {p.name for p in (tmp_path / "rasters").iterdir()} >= {"two_room_5", "two_room_6", "rasters.parquet"}
    monkeypatch.delenv(SCHEDULER_ENV)
    assert not isinstance(scene_task_runner(), DaskTaskRunner)
