"""The one place the map's room labeler is built: ``build_room_labeler(config, checkpoint=None)``.

``questmaps map``, ``map_scene``, the demo, the notebook and the benchmarks call it. The default
checkpoint is ``models/labeler-<profile>-<variant>.pt`` of ``config.labeler``; when that default
file is missing, the training-free ``averaged`` labeler (mean object embedding against the 23
room phrases, Matterport3D-like label frequencies as the prior of empty rooms) stands in and a
note says so. An explicitly named checkpoint must exist.

``config.map.runtime`` picks where the labeler's encoder and the text embedder run: ONNX Runtime
(``auto`` when installed, ``onnx``; the checkpoint is exported once and cached, and no torch is
imported afterwards, see ``questmaps.runtime``) or torch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from questmaps.config import Config, checkpoint_path
from questmaps.errors import CheckpointError


@dataclass
class BuiltLabeler:
    """labeler: a ``RoomLabeler``; embedder: the text embedder of its space; description: one
    line (e.g. ``contrastive (labeler-compact-contrastive.pt)``); notes: what the user should know."""

    labeler: object
    embedder: object
    description: str
    notes: list[str] = field(default_factory=list)


def default_labeler_checkpoint(config: Config) -> Path:
    lab = config.labeler
    return checkpoint_path(f"labeler-{lab.profile}-{lab.variant}.pt")


def build_room_labeler(config: Config, *, checkpoint: str | Path | None = None) -> BuiltLabeler:
    """The map's room labeler (see the module docstring). Raises CheckpointError for a named
    checkpoint that is missing, foreign, or of another embedding space than its embedder."""
    from questmaps import runtime as rt
    from questmaps.embed import build_text_embedder

    runtime = config.map.runtime
    onnx = rt.use_onnx(runtime)
    path = Path(checkpoint) if checkpoint is not None else default_labeler_checkpoint(config)
    if path.is_file():
        if onnx:
            from questmaps.label.onnx_labeler import load_onnx_labeler as load_labeler
        else:
            from questmaps.label.registry import load_labeler

        labeler = load_labeler(path)
        embedder = build_text_embedder(labeler.embedder_name, runtime=runtime)
        labeler.check_embedder(embedder)
        return BuiltLabeler(labeler, embedder, f"{labeler.variant} ({path.name})")
    if checkpoint is not None:
        raise CheckpointError("labeler checkpoint not found", path)
    from questmaps.embed import room_phrase_embeddings
    from questmaps.label.labeler import RoomLabeler
    from questmaps.label.room_types import room_types

    embedder = build_text_embedder("minilm", runtime=runtime)
    prior = np.array([t.frequency for t in room_types()], np.float64)
    labeler = RoomLabeler(
        variant="averaged",
        embedder_name=embedder.name,
        dim=embedder.dim,
        phrase_embeddings=room_phrase_embeddings(embedder),
        phrase_wording="article",
        label_prior=prior / prior.sum(),
    )
    note = (f"models/{path.name} not found: rooms labeled by averaging object embeddings "
            "(untrained baseline)")
    return BuiltLabeler(labeler, embedder, "averaged object embeddings (untrained)", [note])
