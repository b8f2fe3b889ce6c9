"""Scheduled retraining against a real Prefect server: ``prefect server start`` on a free loopback
port (its own PREFECT_HOME), ``python -m flows.retrain --serve --cron ...`` registers the
deployment with its schedule, the server's scheduler books runs from the cron, and a run triggered
through the API completes and registers a tiny checkpoint in a temporary MLflow store.

The flow runs with ``stages=[]`` (nothing for DVC to repro) on a fixture checkpoint, so nothing
is retrained. Skipped, with the reason, when the server does not come up in time.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from processes import stop_group

httpx = pytest.importorskip("httpx")

ROOT = Path(__file__).resolve().parent.parent
STARTUP_S = 120  # a busy 2-core machine takes ~50 s; an idle one ~10 s
CRON = "17 4 * * 1"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(check, timeout: float, interval: float = 0.5):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = check()
        if got:
            return got
        time.sleep(interval)
    return None


def _get(url: str):
    try:
        r = httpx.get(url, timeout=5)
    except httpx.HTTPError:
        return None
    return r if r.status_code == 200 else None


def _env(tmp: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_")}
    return env | {"PREFECT_SERVER_ANALYTICS_ENABLED": "false", "PREFECT_HOME": str(tmp),
                  "PREFECT_LOCAL_STORAGE_PATH": str(tmp / "storage"), "PREFECT_LOGGING_LEVEL": "WARNING"} | extra


@pytest.fixture(scope="module")
def prefect_server(tmp_path_factory):
    home = tmp_path_factory.mktemp("prefect-server")
    port = _free_port()
    api = f"http://127.0.0.1:{port}/api"
    log = (home / "server.log").open("w")
    env = _env(home, PREFECT_SERVER_SERVICES_SCHEDULER_LOOP_SECONDS="2")
    proc = subprocess.Popen(
        [sys.executable, "-m", "prefect", "server", "start", "--host", "127.0.0.1", "--port", str(port), "--no-ui"],
        env=env, cwd=home, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )
    # the MLflow store's tables are made meanwhile (seconds the flow run would otherwise spend)
    store = home / "mlflow.db"
    code = "import sys, mlflow; mlflow.set_tracking_uri('sqlite:///' + sys.argv[1]); mlflow.search_experiments()"
    tables = subprocess.Popen([sys.executable, "-c", code, str(store)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        if not _wait(lambda: proc.poll() is None and _get(f"{api}/health"), STARTUP_S):
            tail = (home / "server.log").read_text()[-300:].strip().replace("\n", " | ")
            pytest.skip(f"prefect server start did not answer /health on port {port} within {STARTUP_S} s: {tail}")
        tables.wait(timeout=120)
        yield api, store
    finally:
        if tables.poll() is None:
            tables.kill()
        stop_group(proc)
        log.close()


def test_served_retraining_deployment_is_scheduled_and_completes_a_run(prefect_server, tmp_path):
    api, store = prefect_server
    ck = tmp_path / "segmenter.pt"
    ck.write_bytes(b"tiny checkpoint")
    metrics = tmp_path / "segmenter.json"
    metrics.write_text(json.dumps({"room_ap50": 0.4, "protocol": "test"}))
    env = _env(tmp_path / "client", PREFECT_API_URL=api, MLFLOW_TRACKING_URI=f"sqlite:///{store}",
               QUESTMAPS_MLFLOW="1")
    log = (tmp_path / "serve.log").open("w")
    serve = subprocess.Popen(
        [sys.executable, "-m", "flows.retrain", "--serve", "--cron", CRON, "--name", "test-retraining"],
        cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )
    try:
        found = _wait(lambda: serve.poll() is None and _get(f"{api}/deployments/name/retrain/test-retraining"), 90)
        assert found, f"no deployment: {(tmp_path / 'serve.log').read_text()[-2000:]}"
        deployment = found.json()
        assert [s["schedule"]["cron"] for s in deployment["schedules"]] == [CRON]
        assert deployment["parameters"] == {"commit": False, "push": False}

        def scheduled():
            r = httpx.post(f"{api}/flow_runs/filter", timeout=5, json={
                "deployments": {"id": {"any_": [deployment["id"]]}},
                "flow_runs": {"state": {"type": {"any_": ["SCHEDULED"]}}}})
            return r.json() if r.status_code == 200 and r.json() else None

        booked = _wait(scheduled, 30)
        assert booked, "the server's scheduler booked no run from the cron schedule"
        assert all(time.strptime(r["next_scheduled_start_time"][:16], "%Y-%m-%dT%H:%M").tm_wday == 0 for r in booked)

        params = {"stages": [], "rescore": False,
                  "champions": {"questmaps-segmenter-test": [str(ck), str(metrics), "room_ap50"]}}
        run = httpx.post(f"{api}/deployments/{deployment['id']}/create_flow_run", timeout=10,
                         json={"parameters": params}).json()

        def finished():
            state = httpx.get(f"{api}/flow_runs/{run['id']}", timeout=5).json()["state"]
            return state if state["type"] in ("COMPLETED", "FAILED", "CRASHED", "CANCELLED") else None

        state = _wait(finished, 90, interval=1)
        assert state is not None and state["type"] == "COMPLETED", (
            f"{state}\n{(tmp_path / 'serve.log').read_text()[-3000:]}")
    finally:
        stop_group(serve)
        log.close()

    from mlflow.tracking import MlflowClient

    model = MlflowClient(tracking_uri=f"sqlite:///{store}").get_registered_model("questmaps-segmenter-test")
    assert {a: int(v) for a, v in model.aliases.items()} == {"champion": 1, "challenger": 1}
