"""The one place that talks to MLflow: params (flattened), metrics, small artefacts, tags.

The tracking URI comes from ``MLFLOW_TRACKING_URI``; unset, it is a sqlite file ``mlflow.db`` in
the current directory (MLflow 3 refuses a bare file store unless told otherwise). Nothing here is
required for the library to work: with ``enabled=False`` every call is a no-op.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any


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


def register_checkpoint(
    *,
    name: str,
    checkpoint: str | Path,
    metric: str,
    value: float,
    higher_is_better: bool = True,
    alias: str = "champion",
    protocol: str | None = None,
) -> tuple[int, bool]:
    """Register ``checkpoint`` as a new version of model ``name`` inside the active run.

    The checkpoint file travels as an artefact of a pyfunc model (the library loads it with its
    own loader; the pyfunc wrapper only carries it). The version gets the ``alias`` when its
    ``metric`` beats the current alias holder's (or there is none). ``protocol`` names how
    ``value`` was measured (the metrics JSON's ``protocol``; tagged on the version): when the alias
    holder's was measured another way the two numbers are not comparable, so the new version, the
    only one measured the current way, takes the alias and its ``promoted_because`` tag says why.
    Returns (version, promoted).
    """
    import mlflow
    from mlflow.tracking import MlflowClient

    class _CheckpointCarrier(mlflow.pyfunc.PythonModel):
        def predict(self, context, model_input):  # pragma: no cover - not served
            raise NotImplementedError("load the checkpoint with questmaps instead")

    info = mlflow.pyfunc.log_model(
        name=name,
        python_model=_CheckpointCarrier(),
        artifacts={"checkpoint": str(checkpoint)},
        registered_model_name=name,
    )
    version = int(info.registered_model_version)
    client = MlflowClient()
    client.set_model_version_tag(name, str(version), metric, str(value))
    if protocol is not None:
        client.set_model_version_tag(name, str(version), "protocol", protocol)
    try:
        current = client.get_model_version_by_alias(name, alias)
        best = float(current.tags.get(metric, "nan"))
        held_protocol = current.tags.get("protocol")
    except Exception:  # noqa: BLE001 - no alias holder yet (mlflow raises several types)
        best, held_protocol = float("nan"), protocol
    if held_protocol != protocol:
        better = True
        client.set_model_version_tag(
            name, str(version), "promoted_because",
            f"{metric} of version {current.version} was measured by protocol {held_protocol or '(none)'}, "
            f"this one by {protocol or '(none)'}: not comparable",
        )
    else:
        better = math.isnan(best) or (value > best if higher_is_better else value < best)
    if better:
        client.set_registered_model_alias(name, alias, str(version))
    return version, better
