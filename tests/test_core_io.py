import json
import os

import pytest

from questmaps.io.atomic import atomic_dir, atomic_path
from questmaps.tracking import flatten, log_run


def test_atomic_path_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.json"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


def test_atomic_dir_replaces_whole_folder(tmp_path):
    target = tmp_path / "bundle"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with atomic_dir(target) as tmp:
        (tmp / "new.txt").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == ["new.txt"]
    with pytest.raises(ValueError), atomic_dir(target) as tmp:
        (tmp / "partial.txt").write_text("x")
        raise ValueError
    assert sorted(p.name for p in target.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bundle"]


def test_atomic_outputs_get_the_usual_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        with atomic_path(tmp_path / "f.txt") as tmp:
            tmp.write_text("x")
        with atomic_dir(tmp_path / "d") as tmp:
            (tmp / "a").write_text("y")
    finally:
        os.umask(old)
    assert (tmp_path / "f.txt").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "d").stat().st_mode & 0o777 == 0o755


def test_flatten_and_mlflow_sqlite_run(tmp_path, monkeypatch):
    assert flatten({"a": {"b": 1, "c": [1, 2]}, "d": "x"}) == {"a.b": 1, "a.c": "1,2", "d": "x"}
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'm.db'}")
    monkeypatch.chdir(tmp_path)
    art = tmp_path / "a.json"
    art.write_text(json.dumps({"x": 1}))
    log_run(
        experiment="test", run_name="r", params={"p": {"q": 2}}, metrics={"m": 0.5, "nan": float("nan")},
        artifacts=[art], tags={"ablation": "x"},
    )
    import mlflow

    runs = mlflow.search_runs(experiment_names=["test"])
    assert len(runs) == 1
    assert runs.iloc[0]["metrics.m"] == 0.5
    assert runs.iloc[0]["params.p.q"] == "2"
    assert runs.iloc[0]["tags.ablation"] == "x"


@pytest.fixture
def registry_checkpoint(tmp_path, monkeypatch):
    """A checkpoint file to register, in a new sqlite store of its own."""
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'm.db'}")
    monkeypatch.chdir(tmp_path)
    ck = tmp_path / "model.pt"
    ck.write_bytes(b"weights")
    return ck


def test_register_checkpoint_promotes_only_better_versions(registry_checkpoint):
    from questmaps.registry import register_checkpoint
    from questmaps.tracking import start_run

    ck = registry_checkpoint
    results = []
    for value in (0.5, 0.4, 0.7):
        ck.write_bytes(f"weights {value}".encode())  # an unchanged checkpoint is not registered again
        with start_run(experiment="reg", run_name=f"v{value}"):
            results.append(register_checkpoint(name="seg", checkpoint=ck, metric="ap", value=value))
    assert [r[1] for r in results] == [True, False, True]
    from mlflow.tracking import MlflowClient

    assert str(MlflowClient().get_model_version_by_alias("seg", "champion").version) == "3"


def test_register_checkpoint_does_not_compare_across_protocols(registry_checkpoint):
    from mlflow.tracking import MlflowClient

    from questmaps.registry import register_checkpoint
    from questmaps.tracking import start_run

    ck = registry_checkpoint
    results = []
    # v1 measured the old way (no protocol) scores high; v2 measured by protocol "b" scores lower
    # but the numbers are not comparable, so v2 takes the alias; v3 (same protocol, lower) does not.
    for value, protocol in ((0.9, None), (0.6, "b"), (0.5, "b"), (0.7, "b")):
        ck.write_bytes(f"weights {value}".encode())
        with start_run(experiment="reg", run_name=f"v{value}"):
            results.append(register_checkpoint(name="seg", checkpoint=ck, metric="ap", value=value, protocol=protocol))
    assert [r[1] for r in results] == [True, True, False, True]
    client = MlflowClient()
    assert str(client.get_model_version_by_alias("seg", "champion").version) == "4"
    tags = client.get_model_version("seg", "2").tags
    assert tags["protocol"] == "b" and "not comparable" in tags["promoted_because"]
    assert "promoted_because" not in client.get_model_version("seg", "4").tags


def test_runs_started_side_by_side_on_a_new_store_all_succeed(tmp_path):
    # Processes opening a new sqlite store at once used to race on MLflow's table creation.
    import subprocess
    import sys

    code = (
        "from questmaps.tracking import start_run\n"
        "with start_run(experiment='side', run_name='r') as run:\n"
        "    run.log_metrics({'m': 1.0})\n"
    )
    env = {**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{tmp_path / 'new.db'}"}
    procs = [subprocess.Popen([sys.executable, "-c", code], cwd=tmp_path, env=env, stderr=subprocess.PIPE, text=True)
             for _ in range(3)]
    errors = [p.communicate(timeout=300)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], "\n".join(e[-500:] for e in errors)
    import mlflow

    mlflow.set_tracking_uri(env["MLFLOW_TRACKING_URI"])
    assert len(mlflow.search_runs(experiment_names=["side"])) == 3
