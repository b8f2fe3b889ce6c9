"""Register a checkpoint as a version of its MLflow registered model (see the package docstring)."""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

from questmaps.tracking import SHA_TAG, file_sha256

CHAMPION, CHALLENGER = "champion", "challenger"
MODEL_CODE = Path(__file__).with_name("model_code.py")


class Registration(NamedTuple):
    """version: the new version, or the latest one when nothing was registered (None: none yet);
    promoted: the version took the champion alias; registered: a new version was made;
    why: one line saying what happened and why."""

    version: int | None
    promoted: bool
    registered: bool
    why: str


def model_kind(name: str) -> str:
    """``labeler`` for a registered model whose name says so, else ``segmenter``."""
    return "labeler" if "labeler" in name else "segmenter"


def latest_version(client, name: str):
    """The highest-numbered version of ``name`` (None when the model has none or does not exist)."""
    from mlflow.exceptions import MlflowException

    try:
        versions = client.search_model_versions(f"name='{name}'")
    except MlflowException:
        return None
    return max(versions, key=lambda v: int(v.version), default=None)


def alias_holder(client, name: str, alias: str):
    from mlflow.exceptions import MlflowException

    try:
        return client.get_model_version_by_alias(name, alias)
    except MlflowException:
        return None


def _requirements() -> list[str]:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return [f"questmaps=={version('questmaps')}"]
    except PackageNotFoundError:
        return ["questmaps"]


def _better(value: float, best: float, higher_is_better: bool) -> bool:
    return math.isnan(best) or (value > best if higher_is_better else value < best)


def register_checkpoint(
    *,
    name: str,
    checkpoint: str | Path,
    metric: str,
    value: float,
    kind: str | None = None,
    higher_is_better: bool = True,
    alias: str = CHAMPION,
    protocol: str | None = None,
    training_run_id: str | None = None,
    skip_unchanged: bool = True,
    rescore: Callable[[Path], float] | None = None,
) -> Registration:
    """Register ``checkpoint`` (scored ``value`` of ``metric``) as a new version of model ``name``.

    Nothing is registered when the file's sha256 equals the latest version's (``skip_unchanged``).
    A new version is a pyfunc model (``CheckpointModel``, ``kind`` segmenter | labeler, default
    from the name) carrying the checkpoint, tagged with the metric, ``protocol`` (how ``value``
    was measured), the sha256 and ``training_run_id``; it takes ``challenger``, and ``alias``
    (champion) when it beats the holder's figure. When the holder was measured by another
    protocol, ``rescore(holder_checkpoint) -> float`` measures it the current way (its tags are
    updated); without ``rescore`` the numbers are not comparable, so the new version, the only one
    measured the current way, takes the alias and its ``promoted_because`` tag says why.
    Call inside an active MLflow run (``questmaps.tracking.start_run``).
    """
    import mlflow
    from mlflow.tracking import MlflowClient

    from questmaps.registry.pyfunc import signature

    client = MlflowClient()
    sha = file_sha256(checkpoint)
    latest = latest_version(client, name)
    if skip_unchanged and latest is not None and latest.tags.get(SHA_TAG) == sha:
        return Registration(int(latest.version), False, False,
                            f"checkpoint unchanged since version {latest.version}: not registered")
    held = alias_holder(client, name, alias)
    kind = kind or model_kind(name)
    with warnings.catch_warnings():  # an input example is a scene on disk: the signature says it
        warnings.filterwarnings("ignore", message=".*input example was not provided", category=UserWarning)
        info = mlflow.pyfunc.log_model(
            name=name, python_model=str(MODEL_CODE), artifacts={"checkpoint": str(checkpoint)},
            model_config={"kind": kind}, registered_model_name=name, pip_requirements=_requirements(),
            signature=signature(kind),
        )
    version = str(info.registered_model_version)
    tags = {metric: str(value), SHA_TAG: sha, "kind": kind, "protocol": protocol, "training_run_id": training_run_id}
    for key, tag in tags.items():
        if tag is not None:
            client.set_model_version_tag(name, version, key, tag)
    client.set_registered_model_alias(name, CHALLENGER, version)

    if held is None:
        promoted, why = True, f"version {version} is the first {alias}"
    else:
        best = float(held.tags.get(metric, "nan"))
        held_protocol = held.tags.get("protocol")
        if held_protocol != protocol and rescore is not None:
            from questmaps.registry.uri import resolve_checkpoint

            old = f"{best} by {held_protocol or '(none)'}"
            best = float(rescore(resolve_checkpoint(f"models:/{name}/{held.version}")))
            for key, tag in ((metric, str(best)), ("protocol", protocol), ("rescored_from", old)):
                if tag is not None:
                    client.set_model_version_tag(name, held.version, key, tag)
            held_protocol = protocol
        if held_protocol != protocol:
            promoted = True
            why = (f"{metric} of version {held.version} was measured by protocol {held_protocol or '(none)'}, "
                   f"this one by {protocol or '(none)'}: not comparable")
            client.set_model_version_tag(name, version, "promoted_because", why)
        else:
            promoted = _better(float(value), best, higher_is_better)
            verb = "beats" if promoted else "does not beat"
            why = f"{metric} {value:.4g} {verb} {alias} version {held.version}'s {best:.4g}"
    if promoted:
        client.set_registered_model_alias(name, alias, version)
    return Registration(int(version), promoted, True, why)
