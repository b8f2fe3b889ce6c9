"""Labeler checkpoints: one ``.pt`` file holding a torch state_dict and JSON meta.

The file is ``torch.save({"format": ..., "meta": <JSON string>, "state_dict": {name: tensor}})``
and is read back with ``torch.load(weights_only=True)``: tensors, strings and dicts only, no
pickled objects. ``meta`` always has: schema_version, variant, profile, embedder, dim, labels,
phrase_wording, created (UTC ISO date), seeds and training data; the variant adds its own keys.
"""

from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path
from typing import TYPE_CHECKING

from questmaps.errors import CheckpointError
from questmaps.io.atomic import atomic_path
from questmaps.label.room_types import ROOM_LABELS

if TYPE_CHECKING:
    import torch

CHECKPOINT_FORMAT = "questmaps-labeler"
CHECKPOINT_VERSION = "1.0"


def save_checkpoint(path: str | Path, *, meta: dict, state_dict: dict[str, torch.Tensor]) -> Path:
    """Write a checkpoint atomically; adds schema_version, labels and created to ``meta``."""
    import torch

    meta = dict(meta)
    meta.setdefault("schema_version", CHECKPOINT_VERSION)
    meta.setdefault("labels", list(ROOM_LABELS))
    meta.setdefault("created", _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"))
    payload = {
        "format": CHECKPOINT_FORMAT,
        "meta": json.dumps(meta, sort_keys=True),
        "state_dict": {k: v.detach().cpu().contiguous() for k, v in state_dict.items()},
    }
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def read_checkpoint(path: str | Path) -> tuple[dict, dict[str, torch.Tensor]]:
    """(meta, state_dict) of a checkpoint. ``CheckpointError`` when the file is missing, not a
    labeler checkpoint, of another major schema version, or trained on another label set."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise CheckpointError("labeler checkpoint not found", path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for a corrupt or foreign file
        raise CheckpointError(f"not a readable checkpoint ({type(exc).__name__})", path) from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError("not a questmaps labeler checkpoint", path)
    try:
        meta = json.loads(payload["meta"])
    except (KeyError, TypeError, json.JSONDecodeError):
        raise CheckpointError("checkpoint meta is missing or not JSON", path) from None
    major = str(meta.get("schema_version", "?")).split(".")[0]
    if major != CHECKPOINT_VERSION.split(".")[0]:
        raise CheckpointError(
            f"checkpoint schema {meta.get('schema_version')!r} is not supported (expected {CHECKPOINT_VERSION})", path
        )
    if list(meta.get("labels", [])) != list(ROOM_LABELS):
        raise CheckpointError("checkpoint was trained on another room-label set", path)
    for key in ("variant", "embedder", "dim"):
        if key not in meta:
            raise CheckpointError(f"checkpoint meta lacks {key!r}", path)
    return meta, dict(payload.get("state_dict", {}))


def check_embedder(meta: dict, *, embedder_name: str | None, dim: int | None, path: str | Path | None) -> None:
    """``CheckpointError`` when a checkpoint's embedder or dimension differs from the given ones."""
    if embedder_name is not None and meta["embedder"] != embedder_name:
        raise CheckpointError(
            f"checkpoint was trained on {meta['embedder']!r} embeddings, not {embedder_name!r}", path
        )
    if dim is not None and int(meta["dim"]) != int(dim):
        raise CheckpointError(f"checkpoint expects {meta['dim']}-d embeddings, got {dim}-d", path)
