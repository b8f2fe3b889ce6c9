"""``models:/NAME@ALIAS`` or ``models:/NAME/VERSION`` -> the checkpoint file it carries.

The version's artefacts are downloaded once into ``$QUESTMAPS_REGISTRY_CACHE`` (default
``~/.cache/questmaps/registry``), under ``<name>/<version>/``; a cached copy whose sha256 matches
the version's tag is reused. Every failure (malformed URI, no such store, model, alias or
version, an unreachable tracking server) is a ``CheckpointError`` with one line naming it.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path

from questmaps.errors import CheckpointError

_URI = re.compile(r"^models:/(?P<name>[^/@]+)(?:@(?P<alias>[^/@]+)|/(?P<version>\d+))$")


def is_model_uri(value: object) -> bool:
    return isinstance(value, str) and value.startswith("models:/")


def cache_dir() -> Path:
    env = os.environ.get("QUESTMAPS_REGISTRY_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "questmaps" / "registry"


def _client():
    """A client of the configured store, refusing to create an empty sqlite file on the way."""
    from mlflow.tracking import MlflowClient

    from questmaps.tracking import tracking_uri

    uri = tracking_uri()
    if uri.startswith("sqlite:///") and not Path(uri[len("sqlite:///"):]).is_file():
        raise CheckpointError(f"no MLflow store at {uri[len('sqlite:///'):]} (set MLFLOW_TRACKING_URI)")
    if uri.startswith(("http://", "https://")):  # MLflow's own client retries for minutes
        import httpx

        try:
            httpx.get(uri.rstrip("/") + "/health", timeout=10).raise_for_status()
        except httpx.HTTPError as exc:
            raise CheckpointError(f"MLflow tracking server at {uri} unreachable ({type(exc).__name__})") from None
    return MlflowClient(tracking_uri=uri), uri


def _version(client, uri: str, store: str, name: str, alias: str | None, version: str | None):
    from mlflow.exceptions import MlflowException

    try:
        client.get_registered_model(name)
    except MlflowException as exc:
        if "RESOURCE_DOES_NOT_EXIST" in str(exc.error_code) or "not found" in str(exc).lower():
            raise CheckpointError(f"{uri}: no registered model {name!r} in {store}") from None
        raise CheckpointError(f"{uri}: MLflow store {store} answered: {str(exc).splitlines()[0]}") from None
    except Exception as exc:  # noqa: BLE001 - connection errors come in many types
        raise CheckpointError(f"{uri}: MLflow store {store} unreachable ({type(exc).__name__})") from None
    try:
        if alias is not None:
            return client.get_model_version_by_alias(name, alias)
        return client.get_model_version(name, version)
    except MlflowException:
        held = sorted(client.get_registered_model(name).aliases or {})
        what = f"alias {alias!r}" if alias is not None else f"version {version}"
        known = f" (aliases: {', '.join(held)})" if held else " (no aliases)"
        raise CheckpointError(f"{uri}: registered model {name!r} has no {what}{known}") from None


def _checkpoint_in(model_dir: Path) -> Path | None:
    from mlflow.models import Model

    try:
        flavor = Model.load(str(model_dir)).flavors["python_function"]
        return model_dir / flavor["artifacts"]["checkpoint"]["path"]
    except (OSError, KeyError, TypeError):
        return None


def resolve_checkpoint(uri: str) -> Path:
    """The local checkpoint file of the registered model version ``uri`` (see the module docstring)."""
    from questmaps.tracking import SHA_TAG, file_sha256

    m = _URI.match(uri)
    if m is None:
        raise CheckpointError(f"{uri}: not a registry model URI (expected models:/NAME@ALIAS or models:/NAME/VERSION)")
    client, store = _client()
    mv = _version(client, uri, store, m["name"], m["alias"], m["version"])
    dest = cache_dir() / m["name"] / str(mv.version)
    want = mv.tags.get(SHA_TAG)
    cached = _checkpoint_in(dest) if dest.is_dir() else None
    if cached is not None and cached.is_file() and (want is None or file_sha256(cached) == want):
        return cached
    import mlflow

    dest.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=dest.parent) as tmp:
        try:
            got = Path(mlflow.artifacts.download_artifacts(
                artifact_uri=f"models:/{m['name']}/{mv.version}", dst_path=tmp, tracking_uri=store))
        except Exception as exc:  # noqa: BLE001
            raise CheckpointError(f"{uri}: could not download version {mv.version} ({str(exc).splitlines()[0]})") from None
        if _checkpoint_in(got) is None:
            raise CheckpointError(f"{uri}: version {mv.version} carries no questmaps checkpoint")
        if dest.exists():
            shutil.rmtree(dest)
        shutil.move(str(got), dest)
    path = _checkpoint_in(dest)
    if want is not None and file_sha256(path) != want:
        raise CheckpointError(f"{uri}: downloaded checkpoint does not match version {mv.version}'s sha256")
    return path
