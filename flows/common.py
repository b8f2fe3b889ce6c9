"""Shared wiring for the stage flows: params loading, Prefect settings, the per-scene work cache.

Every DVC stage runs one flow (``python -m flows.<stage>``). Inside a stage, Prefect runs a task
per scene. Task results are cached on their inputs and the task's source, and the work a task
produces is written under ``work/cache/<stage>/<key>/`` — outside the DVC outputs, which DVC
removes before it reruns a stage — and then linked into the stage's output folder. A rerun after
an interruption, or after a change that touches only some scenes, recomputes only what changed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WORK_CACHE = Path(os.environ.get("QUESTMAPS_WORK_CACHE", ROOT / "work" / "cache"))


def configure_environment() -> None:
    """Local, offline Prefect/MLflow settings; all state inside the repository."""
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("PREFECT_HOME", str(ROOT / ".prefect"))
    os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
    # A busy 2-core machine can take longer than the default 20 s to start the local server.
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")
    os.environ.setdefault("PREFECT_RESULTS_PERSIST_BY_DEFAULT", "true")
    os.environ.setdefault("PREFECT_LOCAL_STORAGE_PATH", str(ROOT / ".prefect" / "storage"))
    os.environ.setdefault("MLFLOW_TRACKING_URI", f"sqlite:///{ROOT / 'mlflow.db'}")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")


def stage_args(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--params", type=Path, default=ROOT / "params.yaml", help="params.yaml")
    return p


def work_key(*parts: object) -> str:
    """A short stable hash of JSON-serialisable ``parts`` (what a cached piece of work depends on)."""
    blob = json.dumps(parts, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def link_tree(src: Path, dst: Path) -> None:
    """Make ``dst`` a copy of the folder ``src`` using hard links where the filesystem allows."""
    if dst.exists():
        shutil.rmtree(dst)
    try:
        shutil.copytree(src, dst, copy_function=os.link)
    except OSError:
        if dst.exists():
            shutil.rmtree(dst)
        shutil.copytree(src, dst)


def write_json(path: Path, doc: dict) -> None:
    from questmaps.io.atomic import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
