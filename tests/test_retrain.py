"""The retraining flow's pieces through ``.fn()``: register only what changed, promote only what
is better, commit dvc.lock only when it changed, and refuse --serve without a reachable server."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    monkeypatch.setenv("QUESTMAPS_MLFLOW", "1")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _retrained(tmp: Path, weights: bytes, ap: float, protocol: str = "p") -> tuple[str, str]:
    ck, m = tmp / "segmenter.pt", tmp / "segmenter.json"
    ck.write_bytes(weights)
    m.write_text(json.dumps({"room_ap50": ap, "protocol": protocol}))
    return str(ck), str(m)


def test_register_task_registers_changed_checkpoints_and_promotes_better_ones(store):
    from flows.retrain import register

    name = "questmaps-segmenter-test"
    first = register.fn(name, *_retrained(store, b"w1", 0.5), "room_ap50", rescore=False)
    assert (first["version"], first["registered"], first["champion"]) == (1, True, True)
    same = register.fn(name, *_retrained(store, b"w1", 0.5), "room_ap50", rescore=False)
    assert (same["version"], same["registered"], same["champion"]) == (1, False, False)
    worse = register.fn(name, *_retrained(store, b"w2", 0.4), "room_ap50", rescore=False)
    assert (worse["version"], worse["registered"], worse["champion"]) == (2, True, False)
    better = register.fn(name, *_retrained(store, b"w3", 0.6), "room_ap50", rescore=False)
    assert (better["version"], better["champion"]) == (3, True)
    from mlflow.tracking import MlflowClient

    aliases = MlflowClient().get_registered_model(name).aliases
    assert {a: int(v) for a, v in aliases.items()} == {"champion": 3, "challenger": 3}
    missing = register.fn(name, str(store / "absent.pt"), str(store / "segmenter.json"), "room_ap50")
    assert missing["registered"] is False and "missing" in missing["why"]


def test_dvc_lock_is_committed_only_when_it_changed(tmp_path, monkeypatch):
    import flows.retrain as retrain

    repo = tmp_path / "repo"
    repo.mkdir()
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@example.org"]
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    (repo / "dvc.lock").write_text("schema: '2.0'\n")
    subprocess.run([*git, "-C", str(repo), "add", "dvc.lock"], check=True)
    subprocess.run([*git, "-C", str(repo), "commit", "-qm", "start"], check=True)
    monkeypatch.setattr(retrain, "ROOT", repo)
    monkeypatch.setenv("GIT_AUTHOR_NAME", "t")
    monkeypatch.setenv("GIT_AUTHOR_EMAIL", "t@example.org")
    monkeypatch.setenv("GIT_COMMITTER_NAME", "t")
    monkeypatch.setenv("GIT_COMMITTER_EMAIL", "t@example.org")
    assert retrain.commit_lock.fn([]) is None
    (repo / "dvc.lock").write_text("schema: '2.0'\nstages: {}\n")
    (repo / "other.txt").write_text("not mine to commit")
    sha = retrain.commit_lock.fn([{"model": "questmaps-segmenter-compact-multi", "version": 4, "registered": True}])
    log = subprocess.run(["git", "-C", str(repo), "log", "-1", "--format=%H %s", "--name-only"],
                         capture_output=True, text=True, check=True).stdout
    assert log.startswith(sha) and "questmaps-segmenter-compact-multi v4" in log
    assert "dvc.lock" in log and "other.txt" not in log


def test_serve_needs_a_reachable_server():
    from flows.retrain import server_problem

    assert "prefect server start" in server_problem(None)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    problem = server_problem(f"http://127.0.0.1:{port}/api")  # nothing listens there
    assert f"127.0.0.1:{port}" in problem and "unreachable" in problem


def test_serve_without_prefect_api_url_is_one_line_and_exit_2():
    env = {k: v for k, v in os.environ.items() if k != "PREFECT_API_URL"}
    proc = subprocess.run([sys.executable, "-m", "flows.retrain", "--serve"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines[-1].startswith("error: --serve needs a Prefect server") and "Traceback" not in proc.stderr
