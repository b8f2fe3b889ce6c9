"""Scheduled retraining: rerun the DVC training/evaluation stages, register what improved.

DVC decides what reruns (only stages whose deps or params changed); this flow adds the schedule
and the model registry: each new checkpoint becomes a version of its MLflow registered model and
takes the ``champion`` alias when its headline metric beats the current champion's. A metrics
file's ``protocol`` (how its figures were measured), with the inference ``method`` it names, is
tagged on the version; a champion measured another way is not compared on the number: the new
version takes the alias.

    python -m flows.retrain                       # once, now
    python -m flows.retrain --serve --cron "0 3 * * 1"   # every Monday 03:00 (keeps running)
"""

from __future__ import annotations

import json
import subprocess
import sys

from flows.common import ROOT, configure_environment

configure_environment()

from prefect import flow, get_run_logger, task

from questmaps.tracking import register_checkpoint, start_run

# Registered model -> (checkpoint, metrics file, headline metric).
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


def _lookup(doc: dict, dotted: str) -> float | None:
    cur: object = doc
    for part in dotted.split("."):
        if not isinstance(cur, dict) or part not in cur:
            return None
        cur = cur[part]
    return float(cur) if isinstance(cur, (int, float)) else None


@task(retries=1, retry_delay_seconds=30)
def dvc_repro(stages: tuple[str, ...]) -> str:
    """``dvc repro`` of the given stages (and what they depend on)."""
    proc = subprocess.run(
        [sys.executable, "-m", "dvc", "repro", *stages], cwd=ROOT, capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        raise RuntimeError(f"dvc repro failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return proc.stdout


def measured_by(doc: dict) -> str | None:
    """What a version's figure is compared by: the metrics file's ``protocol`` and, where it names
    one, the inference ``method`` (e.g. with levels turned onto their walls' axes), since a change
    of inference moves the figure as much as a better checkpoint does."""
    protocol, method = doc.get("protocol"), doc.get("method")
    if protocol is None:
        return None
    return f"{protocol} ({method})" if method else str(protocol)


@task
def register(name: str, checkpoint: str, metrics_file: str, metric: str) -> dict:
    ck, mf = ROOT / checkpoint, ROOT / metrics_file
    if not ck.is_file() or not mf.is_file():
        return {"model": name, "registered": False, "why": "checkpoint or metrics missing"}
    doc = json.loads(mf.read_text())
    value = _lookup(doc, metric)
    if value is None:
        return {"model": name, "registered": False, "why": f"{metric} not in {metrics_file}"}
    protocol = measured_by(doc)
    with start_run(experiment="retraining", run_name=name, tags={"stage": "retrain"}) as run:
        run.log_metrics({metric: value})
        version, promoted = register_checkpoint(
            name=name, checkpoint=ck, metric=metric, value=value, protocol=protocol
        )
    return {"model": name, "version": version, "champion": promoted, metric: value, "protocol": protocol}


@flow(name="retrain")
def retrain(stages: tuple[str, ...] = STAGES) -> list[dict]:
    log = get_run_logger()
    log.info(dvc_repro(stages)[-1000:])
    results = [register(n, *spec) for n, spec in CHAMPIONS.items()]
    for r in results:
        log.info(json.dumps(r))
    return results


def main() -> None:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--serve", action="store_true", help="stay running and retrain on a schedule")
    p.add_argument("--cron", default="0 3 * * 1", help="schedule for --serve (cron syntax)")
    args = p.parse_args()
    if args.serve:
        retrain.serve(name="scheduled-retraining", cron=args.cron)
    else:
        print(json.dumps(retrain(), indent=2))


if __name__ == "__main__":
    main()
