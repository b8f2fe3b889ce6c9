"""Segmenter checkpoint files: {"state_dict", "meta"}, read with ``torch.load(weights_only=True)``.

``meta`` (plain JSON types only): schema_version, profile, mode ("multi" | "single"), in_channels,
image_size (px), max_cell_m (coarsest model cell before tiling), classes, arch (the full
``ArchSpec`` as a dict, so loading never depends on params.yaml), trained_on {dataset, seeds,
n_scenes, ...}, params (training parameters), metrics, date (ISO 8601 UTC), command.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from questmaps.errors import CheckpointError
from questmaps.io.atomic import atomic_path
from questmaps.segment.maskrcnn.model import (
    CLASSES,
    ArchSpec,
    MaskRCNN,
    build_maskrcnn,
    load_state_dict_strict,
)
from questmaps.segment.maskrcnn.spec import TRAIN_HINT  # noqa: F401  (re-exported)

CHECKPOINT_SCHEMA_VERSION = "1.0"


def save_checkpoint(model: MaskRCNN, meta: dict[str, Any], path: Path) -> Path:
    """Write ``model``'s weights and ``meta`` to ``path`` atomically."""
    doc = {"state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
           "meta": {"schema_version": CHECKPOINT_SCHEMA_VERSION, **meta}}
    with atomic_path(path) as tmp:
        torch.save(doc, tmp)
    return Path(path)


def read_checkpoint(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """(state_dict, meta) of a segmenter checkpoint; CheckpointError with a how-to on any problem."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError("no segmenter checkpoint here: " + TRAIN_HINT.format(path=path), path)
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - corrupt, truncated, a pickle of foreign classes, ...
        raise CheckpointError(
            f"unreadable checkpoint ({exc.__class__.__name__}); " + TRAIN_HINT.format(path=path), path
        ) from None
    if not isinstance(doc, dict) or "state_dict" not in doc or "meta" not in doc:
        raise CheckpointError("not a questmaps segmenter checkpoint (needs 'state_dict' and 'meta')", path)
    meta = doc["meta"]
    major = str(meta.get("schema_version", "?")).split(".")[0]
    if major != CHECKPOINT_SCHEMA_VERSION.split(".")[0]:
        raise CheckpointError(
            f"checkpoint schema {meta.get('schema_version')!r} is not supported (this questmaps reads "
            f"{CHECKPOINT_SCHEMA_VERSION}); " + TRAIN_HINT.format(path=path), path)
    for key in ("profile", "mode", "in_channels", "image_size", "arch"):
        if key not in meta:
            raise CheckpointError(f"checkpoint meta lacks {key!r}", path)
    if tuple(meta.get("classes", CLASSES)) != CLASSES:
        raise CheckpointError(f"checkpoint classes {meta.get('classes')} are not {list(CLASSES)}", path)
    return doc["state_dict"], meta


def model_from_checkpoint(path: Path) -> tuple[MaskRCNN, dict[str, Any]]:
    """Rebuild the architecture stored in the checkpoint's meta and load its weights strictly."""
    state, meta = read_checkpoint(path)
    arch = ArchSpec.from_dict(meta["arch"])
    model = build_maskrcnn(profile=meta["profile"], in_channels=int(meta["in_channels"]),
                           image_size=int(meta["image_size"]), arch=arch)
    load_state_dict_strict(model, state, Path(path))
    return model, meta


def set_proposals(model: MaskRCNN, proposals: tuple[int, int] | None) -> None:
    """Keep ``proposals`` = (before, after NMS) region proposals at inference (None: unchanged)."""
    if proposals is not None:
        model.rpn._pre_nms_top_n["testing"], model.rpn._post_nms_top_n["testing"] = proposals
