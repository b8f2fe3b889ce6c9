"""Scheduled retraining: rerun the DVC training/evaluation stages, register what changed, promote what improved.

DVC decides what reruns: new scenes (a changed dataset or synth params), changed code or params
make their stages stale, and ``dvc repro`` retrains and re-evaluates only those. This flow adds
the schedule and the model registry (``questmaps.registry``): a checkpoint whose content differs
from its registered model's latest version becomes a new version (``challenger``), tagged with
the training run that wrote it; it takes ``champion`` only when its headline metric beats the
champion's. A metrics file's ``protocol`` (with the inference ``method`` it names) says how a
figure was measured; a champion measured another way is first re-scored by the current
evaluation (the same stage function DVC runs), so the two are compared on equal terms.

    python -m flows.retrain                                   # once, now
    python -m flows.retrain --commit --push                   # ... and commit dvc.lock, dvc push
    PREFECT_API_URL=http://127.0.0.1:4200/api \\
        python -m flows.retrain --serve --cron "0 3 * * 1"    # every Monday 03:00 (keeps running)

``--serve`` needs a Prefect server (``prefect server start``; see the README, "Scheduled
retraining"): the ephemeral server a plain run starts cannot hold a schedule.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from flows.common import ROOT, configure_environment, run_stage

configure_environment()

from prefect import flow, get_run_logger, task

from questmaps.registry import register_checkpoint
from questmaps.tracking import checkpoint_tags, start_run, training_run_id

# Registered model -> (checkpoint, metrics file, headline metric), paths relative to the repository.
CHAMPIONS = {
    "questmaps-segmenter-compact-multi": (
        "models/segmenter-compact-multi.pt", "metrics/segmenter-multi.json", "room_ap50"
    ),
    "questmaps-labeler-compact-contrastive": (
        "models/labeler-compact-contrastive.pt", "metrics/labeler.json", "contrastive.f1"
    ),
}
# ship_models copies the retrained labeler to models/ (the file registered below) and rewrites the cards.
STAGES = ("train_segmenter", "evaluate_segmenter", "train_labeler", "evaluate_labeler", "ship_models")
DEPLOYMENT = "scheduled-retraining"


def _lookup(doc: dict, dotted: str) -> float | None:
    cur: object = doc
    for part in dotted.split("."):
        if not isinstance(cur, dict) or part not in cur:
            return None
        cur = cur[part]
    return float(cur) if isinstance(cur, (int, float)) else None


def _run(cmd: list[str], what: str) -> str:
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{what} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return proc.stdout


@task(retries=1, retry_delay_seconds=30)
def dvc_repro(stages: list[str]) -> str:
    """``dvc repro`` of the given stages (and what they depend on: new scenes come in here)."""
    return _run([sys.executable, "-m", "dvc", "repro", *stages], "dvc repro")


def measured_by(doc: dict) -> str | None:
    """What a version's figure is compared by: the metrics file's ``protocol`` and, where it names
    one, the inference ``method`` (e.g. with levels turned onto their walls' axes), since a change
    of inference moves the figure as much as a better checkpoint does."""
    protocol, method = doc.get("protocol"), doc.get("method")
    if protocol is None:
        return None
    return f"{protocol} ({method})" if method else str(protocol)


def rescore_segmenter(checkpoint: Path) -> float:
    """``room_ap50`` of ``checkpoint`` by the evaluation ``evaluate_segmenter@multi`` runs."""
    from questmaps.config import load_config, to_plain
    from questmaps.segment.build import build_evaluated_segmenter
    from questmaps.segment.evaluate import evaluate_segmenter

    config = load_config(ROOT / "params.yaml")
    seg, operating = build_evaluated_segmenter(config, "multi", checkpoint=checkpoint)
    with tempfile.TemporaryDirectory() as tmp:
        m = evaluate_segmenter(
            scenes_dir=ROOT / "data" / "scenes", out_metrics=Path(tmp) / "m.json", segmenter=seg, out_dir=tmp,
            split="test", raster_params=to_plain(config.raster), name="multi", operating_threshold=operating,
        )
    return float(m["room_ap50"])


def rescore_labeler(checkpoint: Path) -> float:
    """``f1`` of ``checkpoint`` by the evaluation ``evaluate_labeler`` runs (its own variant)."""
    from questmaps.config import load_config, to_plain
    from questmaps.label.evaluate import evaluate_labeler

    lab = load_config(ROOT / "params.yaml").labeler
    with tempfile.TemporaryDirectory() as tmp:
        res = evaluate_labeler(
            checkpoints=[checkpoint], scenes_dir=ROOT / "data" / "scenes", out_metrics=Path(tmp) / "m.json",
            out_dir=Path(tmp), split="test", seed=lab.seed, furnished_test_rooms=lab.furnished_test_rooms,
            llm_path=None, tagger=to_plain(lab.tagger), track=False,
        )
    return float(res[res["variants"][0]]["f1"])


def _rescorer(name: str, enabled: bool):
    if not enabled:
        return None
    fn = rescore_labeler if "labeler" in name else rescore_segmenter

    def rescore(path: Path) -> float:
        try:
            return fn(path)
        except Exception as exc:  # noqa: BLE001 - an old champion that no longer loads loses its alias
            get_run_logger().warning(f"{name}: could not re-score the champion ({exc}); not compared")
            return math.nan

    return rescore


@task
def register(name: str, checkpoint: str, metrics_file: str, metric: str, rescore: bool = True) -> dict:
    ck, mf = ROOT / checkpoint, ROOT / metrics_file
    if not ck.is_file() or not mf.is_file():
        return {"model": name, "registered": False, "why": "checkpoint or metrics missing"}
    doc = json.loads(mf.read_text())
    value = _lookup(doc, metric)
    if value is None:
        return {"model": name, "registered": False, "why": f"{metric} not in {metrics_file}"}
    protocol = measured_by(doc)
    tags = checkpoint_tags(ck)
    trained_by = training_run_id(tags["checkpoint_sha256"], experiment="labeler" if "labeler" in name else "segmenter")
    with start_run(experiment="retraining", run_name=name, tags={"stage": "retrain", **tags}) as run:
        run.log_metrics({metric: value})
        reg = register_checkpoint(name=name, checkpoint=ck, metric=metric, value=value, protocol=protocol,
                                  training_run_id=trained_by, rescore=_rescorer(name, rescore))
    return {"model": name, "version": reg.version, "registered": reg.registered, "champion": reg.promoted,
            "why": reg.why, metric: value, "protocol": protocol, "training_run_id": trained_by}


@task
def commit_lock(results: list[dict]) -> str | None:
    """``git commit dvc.lock`` when retraining changed it; returns the commit or None."""
    if subprocess.run(["git", "diff", "--quiet", "--", "dvc.lock"], cwd=ROOT, check=False).returncode == 0:
        return None
    changed = [f"{r['model']} v{r['version']}" for r in results if r.get("registered")]
    message = "Retrained: dvc.lock" + (f" ({', '.join(changed)})" if changed else "")
    _run(["git", "commit", "-m", message, "--", "dvc.lock"], "git commit dvc.lock")
    return _run(["git", "rev-parse", "HEAD"], "git rev-parse").strip()


@task(retries=2, retry_delay_seconds=60)
def dvc_push() -> str:
    return _run([sys.executable, "-m", "dvc", "push"], "dvc push (is a DVC remote configured?)")


@flow(name="retrain")
def retrain(
    stages: tuple[str, ...] = STAGES,
    champions: dict[str, list[str]] | None = None,
    commit: bool = False,
    push: bool = False,
    rescore: bool = True,
) -> list[dict]:
    """stages: what ``dvc repro`` reruns (empty: register what is there, retrain nothing);
    champions: registered model -> [checkpoint, metrics file, metric] (default ``CHAMPIONS``);
    commit / push: commit a changed ``dvc.lock`` / ``dvc push`` the outputs afterwards;
    rescore: re-evaluate a champion measured by another protocol before comparing."""
    log = get_run_logger()
    if stages:
        log.info(dvc_repro(list(stages))[-1000:])
    specs = champions if champions is not None else {n: list(s) for n, s in CHAMPIONS.items()}
    results = [register(n, *spec, rescore=rescore) for n, spec in specs.items()]
    for r in results:
        log.info(json.dumps(r))
    if commit:
        sha = commit_lock(results)
        log.info(f"committed dvc.lock as {sha}" if sha else "dvc.lock unchanged: nothing to commit")
    if push:
        log.info(dvc_push()[-500:])
    return results


def server_problem(url: str | None) -> str | None:
    """Why ``--serve`` cannot schedule against ``url`` (PREFECT_API_URL), or None when it can."""
    if not url:
        return ("--serve needs a Prefect server: run `prefect server start` and set "
                "PREFECT_API_URL=http://127.0.0.1:4200/api (a plain run uses a temporary server that holds no schedule)")
    import httpx

    try:
        ok = httpx.get(url.rstrip("/") + "/health", timeout=10).status_code == 200
    except httpx.HTTPError as exc:
        return f"Prefect server at {url} unreachable ({type(exc).__name__}); start it with `prefect server start`"
    return None if ok else f"Prefect server at {url} answered /health with an error"


def main() -> None:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--serve", action="store_true", help="register the deployment and retrain on a schedule")
    p.add_argument("--cron", default="0 3 * * 1", help="schedule for --serve (cron syntax, UTC)")
    p.add_argument("--name", default=DEPLOYMENT, help="deployment name for --serve")
    p.add_argument("--commit", action="store_true", help="commit dvc.lock when retraining changed it")
    p.add_argument("--push", action="store_true", help="dvc push the new outputs to the DVC remote")
    args = p.parse_args()
    params = {"commit": args.commit, "push": args.push}
    if args.serve:
        problem = server_problem(os.environ.get("PREFECT_API_URL"))
        if problem:
            print(f"error: {problem}", file=sys.stderr)
            raise SystemExit(2)
        retrain.serve(name=args.name, cron=args.cron, parameters=params, pause_on_shutdown=False)
    else:
        print(json.dumps(retrain(**params), indent=2))


if __name__ == "__main__":
    run_stage(main)
