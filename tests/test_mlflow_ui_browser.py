"""`mlflow ui` in a real browser (headless Debian chromium through playwright): training and
evaluation runs tagged the way the pipeline tags them (one ablation scheme, the checkpoint sha256
and training run an evaluation scored) are shown side by side on MLflow's compare page — the
single- vs multi-channel segmenters and the averaged vs transformer labelers. Screenshots go to
out/mlflow-ui/. Skipped without chromium or when the MLflow server does not start."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import urllib.parse
from pathlib import Path

import pytest
from processes import stop_group
from serve_browser import browser_missing, chromium_page, free_port

from questmaps.tracking import (
    ablation_tags,
    checkpoint_tags,
    log_run,
    scored_checkpoint_tags,
    start_run,
)

pytestmark = pytest.mark.skipif(browser_missing() is not None, reason=str(browser_missing()))

SHOTS = Path(__file__).resolve().parents[1] / "out" / "mlflow-ui"
STARTUP_S = 180


def _log_pipeline_runs(tmp: Path) -> dict[str, dict[str, str]]:
    """Training and evaluation runs as the stages log them; returns {experiment: {run name: run id}}."""
    import mlflow

    for mode, ap, tr in (("multi", 0.91, 0.78), ("single", 0.83, 0.64)):
        ck = tmp / f"segmenter-compact-{mode}.pt"
        ck.write_bytes(f"{mode} weights".encode())
        with start_run(experiment="segmenter", run_name=f"train-compact-{mode}",
                       tags={**ablation_tags(channels=mode, augment=True), "stage": "train_segmenter"}) as run:
            run.log_params({"mode": mode, "epochs": 12})
            run.log_metrics({"best_val_room_ap50": ap + 0.02})
            run.set_tags(checkpoint_tags(ck))
        log_run(experiment="segmentation", run_name=f"evaluate-{mode}", params={"segmenter": "maskrcnn", "mode": mode},
                metrics={"room_ap50": ap, "transition_ap50": tr},
                tags={"comparison": "channels", "segmenter": mode, "stage": "evaluate_segmenter",
                      **scored_checkpoint_tags(ck, experiment="segmenter", channels=mode, align=True)})
    for variant, f1 in (("averaged", 0.41), ("contrastive", 0.62)):
        ck = tmp / f"labeler-{variant}.pt"
        ck.write_bytes(f"{variant} weights".encode())
        log_run(experiment="labeler", run_name=f"train-{variant}", params={"variant": variant},
                tags={"stage": "train_labeler", **checkpoint_tags(ck), **ablation_tags(variant=variant)})
        log_run(experiment="labeler", run_name=f"evaluate-{variant}", params={"variant": variant},
                metrics={"f1": f1, "map": f1 + 0.1},
                tags={"stage": "evaluate_labeler", **scored_checkpoint_tags(ck, experiment="labeler", variant=variant)})
    out: dict[str, dict[str, str]] = {}
    for exp in ("segmenter", "segmentation", "labeler"):
        e = mlflow.get_experiment_by_name(exp)
        out[exp] = {"_id": e.experiment_id} | {
            r.info.run_name: r.info.run_id for r in mlflow.search_runs([e.experiment_id], output_format="list")}
    return out


@pytest.fixture(scope="module")
def mlflow_ui(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mlflow-ui")
    db = f"sqlite:///{tmp / 'mlflow.db'}"
    old = os.environ.get("MLFLOW_TRACKING_URI")
    os.environ["MLFLOW_TRACKING_URI"] = db
    try:
        runs = _log_pipeline_runs(tmp)
    finally:
        if old is None:
            os.environ.pop("MLFLOW_TRACKING_URI")
        else:
            os.environ["MLFLOW_TRACKING_URI"] = old
    port = free_port()
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "DO_NOT_TRACK": "true"}
    log = (tmp / "ui.log").open("w")
    proc = subprocess.Popen(
        # `mlflow ui` is `mlflow server` with 4 workers, whose supervisor kills workers that start
        # slowly on a busy machine; one worker serves the same UI
        [sys.executable, "-m", "mlflow", "server", "--backend-store-uri", db, "--host", "127.0.0.1",
         "--port", str(port), "--workers", "1"],
        cwd=tmp, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    try:
        import httpx

        end = time.monotonic() + STARTUP_S
        while True:
            try:
                if httpx.get(url + "/health", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > end or proc.poll() is not None:
                pytest.skip(f"mlflow ui did not answer on port {port} within {STARTUP_S} s: "
                            + (tmp / "ui.log").read_text()[-300:].replace("\n", " | "))
            time.sleep(0.5)
        yield url, runs
    finally:
        stop_group(proc)
        log.close()


def _compare(page, url: str, experiment: str, run_ids: list[str], metric: str) -> str:
    """Open MLflow's compare page for ``run_ids``; returns its text once ``metric`` shows."""
    query = urllib.parse.urlencode({"runs": json.dumps(run_ids), "experiments": json.dumps([experiment])})
    page.goto("about:blank")  # a new document: the single-page app routes a bare hash change lazily
    page.goto(f"{url}/#/compare-runs?{query}")
    page.get_by_text(metric, exact=True).first.wait_for(timeout=90_000)
    page.wait_for_timeout(1500)
    return page.inner_text("body")


def test_mlflow_ui_compares_the_ablations_side_by_side(mlflow_ui):
    url, runs = mlflow_ui
    SHOTS.mkdir(parents=True, exist_ok=True)
    seg = runs["segmentation"]
    # tall: the compare page scrolls inside its own panel, so a full-page screenshot shows one screen
    with chromium_page(width=1600, height=2600) as (page, problems):
        body = _compare(page, url, seg["_id"], [seg["evaluate-multi"], seg["evaluate-single"]], "room_ap50")
        assert "evaluate-multi" in body and "evaluate-single" in body
        assert "0.91" in body and "0.83" in body
        assert "channels=multi, augment=true, align=true" in body and "channels=single, augment=true, align=true" in body
        assert runs["segmenter"]["train-compact-multi"] in body  # the training run each evaluation scored
        page.screenshot(path=str(SHOTS / "segmenter-channels.png"))

        lab = runs["labeler"]
        body = _compare(page, url, lab["_id"], [lab["evaluate-averaged"], lab["evaluate-contrastive"]], "f1")
        assert "evaluate-averaged" in body and "evaluate-contrastive" in body
        assert "0.41" in body and "0.62" in body
        assert "variant=averaged" in body and "variant=contrastive" in body
        page.screenshot(path=str(SHOTS / "labeler-variants.png"))
    assert not [p for p in problems if "request outside" in p], problems
