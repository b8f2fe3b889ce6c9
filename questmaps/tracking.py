"""The one place that talks to MLflow runs: params (flattened), metrics, small artefacts, tags
(the model registry is ``questmaps.registry``).

The tracking URI comes from ``MLFLOW_TRACKING_URI``; unset, it is a sqlite file ``mlflow.db`` in
the current directory (MLflow 3 refuses a bare file store unless told otherwise). Nothing here is
required for the library to work: with ``enabled=False`` every call is a no-op.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

SHA_TAG = "checkpoint_sha256"  # the tag naming the sha256 of the checkpoint a run or model version holds

def tracking_uri() -> str:
    return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path.cwd() / 'mlflow.db'}"


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dict -> {"a.b.c": value}; lists become strings (MLflow params are flat strings)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, key + "."))
        elif isinstance(v, (list, tuple)):
            out[key] = ",".join(str(x) for x in v)
        else:
            out[key] = v
    return out


class Run:
    """A thin handle over an active MLflow run (or a no-op when tracking is disabled)."""

    def __init__(self, active: bool):
        self.active = active

    def log_params(self, params: Mapping[str, Any]) -> None:
        if self.active:
            import mlflow

            flat = {k: str(v)[:500] for k, v in flatten(params).items()}
            mlflow.log_params(flat)

    def log_metrics(self, metrics: Mapping[str, Any], step: int | None = None) -> None:
        if not self.active:
            return
        import mlflow

        flat = {
            k: float(v)
            for k, v in flatten(metrics).items()
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v))
        }
        if flat:
            mlflow.log_metrics(flat, step=step)

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        if self.active and Path(path).exists():
            import mlflow

            mlflow.log_artifact(str(path), artifact_path=artifact_path)

    def set_tags(self, tags: Mapping[str, Any]) -> None:
        if self.active:
            import mlflow

            mlflow.set_tags({k: str(v) for k, v in tags.items()})


def _store_lock(uri: str) -> contextlib.AbstractContextManager:
    """An inter-process lock beside a local sqlite store (no-op for other stores).

    Two processes opening a new sqlite store at once (e.g. the multi- and single-channel trainings
    started side by side) would both run MLflow's table creation and one would fail with "table ...
    already exists"; so would two creating the same experiment.
    """
    prefix = "sqlite:///"
    if not uri.startswith(prefix):
        return contextlib.nullcontext()
    from filelock import FileLock

    db = Path(uri[len(prefix):])
    db.parent.mkdir(parents=True, exist_ok=True)
    return FileLock(str(db) + ".lock", timeout=600)


@contextlib.contextmanager
def start_run(
    *,
    experiment: str,
    run_name: str,
    tags: Mapping[str, Any] | None = None,
    nested: bool = False,
    enabled: bool = True,
) -> Iterator[Run]:
    """Open an MLflow run in ``experiment`` (created if missing); yields a :class:`Run`."""
    if not enabled or os.environ.get("QUESTMAPS_MLFLOW", "1") == "0":
        yield Run(False)
        return
    import mlflow

    os.environ.setdefault("MLFLOW_ALLOW_FILE_STORE", "true")
    uri = tracking_uri()
    mlflow.set_tracking_uri(uri)
    with _store_lock(uri):  # the first process to touch a new store creates its tables
        mlflow.set_experiment(experiment)
    with mlflow.start_run(run_name=run_name, nested=nested, tags=dict(tags or {})):
        yield Run(True)


def log_run(
    *,
    experiment: str,
    run_name: str,
    params: Mapping[str, Any] | None = None,
    metrics: Mapping[str, Any] | None = None,
    artifacts: list[str | Path] | None = None,
    tags: Mapping[str, Any] | None = None,
    enabled: bool = True,
) -> None:
    """Log one finished result as a single MLflow run (what evaluate stages call)."""
    with start_run(experiment=experiment, run_name=run_name, tags=tags, enabled=enabled) as run:
        run.log_params(params or {})
        run.log_metrics(metrics or {})
        for a in artifacts or []:
            run.log_artifact(a)


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def checkpoint_tags(path: str | Path) -> dict[str, str]:
    """What a run records about the checkpoint it trained or scored: its file name and sha256."""
    p = Path(path)
    return {"checkpoint": p.name, SHA_TAG: file_sha256(p)} if p.is_file() else {}


def _training_run(sha256: str, *, experiment: str):
    """The latest run in ``experiment`` tagged ``checkpoint_sha256 = sha256`` whose ``stage`` is
    train_* (the training run that wrote that checkpoint), or None."""
    if os.environ.get("QUESTMAPS_MLFLOW", "1") == "0":
        return None
    import mlflow

    mlflow.set_tracking_uri(tracking_uri())
    exp = mlflow.get_experiment_by_name(experiment)
    if exp is None:
        return None
    runs = mlflow.search_runs(
        experiment_ids=[exp.experiment_id], output_format="list", max_results=1, order_by=["start_time DESC"],
        filter_string=f"tags.checkpoint_sha256 = '{sha256}' and tags.stage LIKE 'train%'",
    )
    return runs[0] if runs else None


def training_run_id(sha256: str, *, experiment: str) -> str | None:
    """The id of the run in ``experiment`` that trained the checkpoint of this sha256, or None."""
    run = _training_run(sha256, experiment=experiment)
    return run.info.run_id if run is not None else None


#: The ablation axes, in the order the ``ablation`` tag names them.
ABLATION_AXES = ("channels", "variant", "augment", "align")


def ablation_tags(**axes: Any) -> dict[str, str]:
    """The one ablation tag scheme of training and evaluation runs.

    ``ablation`` is the arm, e.g. ``channels=multi, augment=true, align=true`` (the axes given,
    in ``ABLATION_AXES`` order: segmenter channels, labeler variant, training augmentation,
    alignment of levels at inference), and each axis is a tag of its own (``ablation.channels``
    ...), so ``mlflow ui`` filters ``tags."ablation.channels" = 'single'`` or groups by
    ``ablation``. None values are left out; booleans are written ``true`` / ``false``.
    """
    given = {k: (str(v).lower() if isinstance(v, bool) else str(v)) for k, v in axes.items() if v is not None}
    order = [k for k in ABLATION_AXES if k in given] + sorted(set(given) - set(ABLATION_AXES))
    if not order:
        return {}
    return {"ablation": ", ".join(f"{k}={given[k]}" for k in order)} | {f"ablation.{k}": given[k] for k in order}


def scored_checkpoint_tags(checkpoint: str | Path, *, experiment: str, **axes: Any) -> dict[str, str]:
    """The tags of an evaluation run that scored ``checkpoint``: its name and sha256, the id of
    the training run that wrote it (``training_run_id``, looked up in ``experiment`` by the
    sha256), and the ablation tags: the training run's axes, plus or overridden by ``axes``."""
    tags = checkpoint_tags(checkpoint)
    inherited: dict[str, Any] = {}
    if tags:
        run = _training_run(tags["checkpoint_sha256"], experiment=experiment)
        if run is not None:
            tags["training_run_id"] = run.info.run_id
            inherited = {k[len("ablation."):]: v for k, v in run.data.tags.items() if k.startswith("ablation.")}
    return tags | ablation_tags(**(inherited | {k: v for k, v in axes.items() if v is not None}))
