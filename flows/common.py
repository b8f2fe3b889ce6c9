"""Shared wiring for the stage flows: params loading, Prefect settings, the per-scene work cache.

Every DVC stage runs one flow (``python -m flows.<stage>``). Inside a stage, Prefect runs a task
per scene. The work a task produces is written under ``work/cache/<stage>/<key>/`` — outside the
DVC outputs, which DVC removes before it reruns a stage — and then linked into the stage's output
folder. The key hashes the content of the scene's files, the settings and the stage's code
(``code_fingerprint``); ``completed_work`` writes a piece under a temporary name and renames it
when done. That folder is the one cache inside a stage (Prefect task results are not cached):
a rerun after an interruption, or after a change that touches only some scenes, recomputes only
what changed, and a deleted cache only causes recomputation.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import shutil
import sys
from collections.abc import Callable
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


class _UserErrorFilter(logging.Filter):
    """Drops Prefect's record of a run that failed on a ``QuestmapsError`` (a user's bad input,
    with its traceback): :func:`run_stage` says it in one line."""

    def filter(self, record: logging.LogRecord) -> bool:
        from questmaps.errors import QuestmapsError

        exc = record.exc_info[1] if record.exc_info else None
        if isinstance(exc, QuestmapsError):
            return False
        # a task's end state names its exception without the exception itself
        msg = record.getMessage()
        return "encountered an exception" not in msg or not any(
            f"exception {name}:" in msg for name in _error_names(QuestmapsError))


def _error_names(cls: type) -> set[str]:
    """The names of ``cls`` and its subclasses, at any depth."""
    return {cls.__name__}.union(*(_error_names(c) for c in cls.__subclasses__()))


def run_stage(main: Callable[[], object]) -> None:
    """Run a stage's ``main``. Bad input (a ``QuestmapsError``: a missing file, a malformed
    params file, a checkpoint that is not there) ends it with one line on stderr naming the file
    and the problem, and the error's exit code; any other exception keeps its traceback."""
    from questmaps.errors import QuestmapsError

    for name in ("prefect.flow_runs", "prefect.task_runs"):
        log = logging.getLogger(name)
        if not any(isinstance(f, _UserErrorFilter) for f in log.filters):
            log.addFilter(_UserErrorFilter())
    try:
        main()
    except QuestmapsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(exc.exit_code) from None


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


def content_hash(files: list[Path]) -> str:
    """sha256 (16 hex) over the names and bytes of ``files``, read in blocks."""
    h = hashlib.sha256()
    for f in files:
        f = Path(f)
        h.update((f.relative_to(ROOT).as_posix() if f.is_relative_to(ROOT) else f.name).encode() + b"\0")
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 22), b""):
                h.update(block)
    return h.hexdigest()[:16]


def code_fingerprint(module: str) -> str:
    """A hash of the code ``python -m module`` runs (its import closure, ``flows.closure``) and
    the packaged data it reads: part of every per-scene work key, so work done by older code is
    never taken for the new code's."""
    from flows.closure import data_files, import_closure

    closure = import_closure(module)
    files = set(closure) | {f for d in data_files(closure) for f in d.rglob("*") if f.is_file()}
    return content_hash(sorted(f for f in files if "__pycache__" not in f.parts))


def _pid_alive(pid: str) -> bool:
    try:
        os.kill(int(pid), 0)
    except (ValueError, ProcessLookupError):
        return False
    except PermissionError:
        return True
    return True


def completed_work(dst: Path, produce) -> dict:
    """The row of a finished piece of work in the folder ``dst``, producing it when absent.

    ``produce(tmp)`` writes into a fresh temporary folder beside ``dst`` and returns a
    JSON-serialisable row; the folder is renamed to ``dst`` only when ``produce`` returned, so a
    killed run leaves no half-written ``dst`` and the next run redoes just that piece.
    """
    done = dst / "row.json"
    if done.is_file():
        return json.loads(done.read_text())
    dst.parent.mkdir(parents=True, exist_ok=True)
    for old in dst.parent.glob(f".{dst.name}.partial-*"):  # left by a killed run
        if not _pid_alive(old.name.rsplit("-", 1)[1]):
            shutil.rmtree(old, ignore_errors=True)
    tmp = dst.parent / f".{dst.name}.partial-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        row = produce(tmp)
        (tmp / "row.json").write_text(json.dumps(row, sort_keys=True, default=str))
        if dst.exists():  # an earlier incomplete folder of the same key
            shutil.rmtree(dst)
        os.rename(tmp, dst)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return row
